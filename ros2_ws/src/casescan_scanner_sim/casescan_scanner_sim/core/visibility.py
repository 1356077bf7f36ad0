"""What the laser scanner measures: its field, depth band, incidence and stereo rules (ROS-free).

One set of rules and defaults for every model of the scanner: the frame-by-frame laser
(:class:`~.laser.LaserScanner`, both backends; the native kernel repeats the same float32
arithmetic in C) and the fast coverage estimate (:class:`~.coverage_estimate.SurfaceGrid`,
:func:`~.coverage_estimate.line_of_sight_exclusion`).

A surface point is measured from a scanner pose when

* it lies in the **field**: in the scanner frame (optical convention, ``z`` the viewing
  direction, ``x`` the direction of travel) ``|x / z| <= tan(fan_angle / 2)`` and
  ``|y / z| <= tan(sector_angle / 2)`` (:func:`in_field`);
* its depth ``z`` lies in the **band** ``[standoff_min, standoff_max]``;
* the laser ray reaches it first and meets the surface at an **incidence** (angle between
  ray and normal) of at most :data:`MAX_INCIDENCE`;
* both **stereo cameras** (:func:`camera_centres`, :data:`CAMERA_BASELINE` apart along the
  scanner's :data:`CAMERA_AXIS`) face the surface there and see it unoccluded
  (:func:`stereo_visible`; camera fields of view are not modelled).

Lengths in m, angles in rad.
"""
from __future__ import annotations

import math
from typing import Any, Sequence, Tuple

import numpy as np

from casescan_scanner_sim.core.raycast import SEGMENT_TFAR

#: Largest accepted angle between a laser ray and the surface normal, rad.
MAX_INCIDENCE = math.radians(70.0)
#: Distance between the two camera centres, m.
CAMERA_BASELINE = 0.2
#: Scanner axis along which the cameras sit, symmetric about the laser origin.
CAMERA_AXIS = 'x'
#: Offset of camera-ray origins off the surface, along the sensor-facing normal, m.
SURFACE_EPS = 2e-5
#: Allowed values of ``camera_axis``.
CAMERA_AXES = ('x', 'y')


def camera_centres(baseline: float = CAMERA_BASELINE, axis: str = CAMERA_AXIS) -> np.ndarray:
    """Return the two camera centres in the scanner frame.

    :param baseline: distance between them, m.
    :param axis: ``'x'`` or ``'y'``: the scanner axis they sit on.
    :returns: ``(2, 3)`` positions, m: ``-baseline / 2`` then ``+baseline / 2`` on the axis.
    """
    cams = np.zeros((2, 3))
    k = CAMERA_AXES.index(axis)
    cams[0, k] = -baseline / 2.0
    cams[1, k] = baseline / 2.0
    return cams


def in_field(points_scanner: np.ndarray, tan_u: float, tan_v: float, standoff_min: float,
             standoff_max: float) -> np.ndarray:
    """Which points lie in the laser field and the depth band (geometry only).

    :param points_scanner: ``(K, 3)`` points in the scanner frame, m.
    :param tan_u: ``tan(fan_angle / 2)`` (or less, to shrink the field).
    :param tan_v: ``tan(sector_angle / 2)``.
    :param standoff_min: nearest depth, m.
    :param standoff_max: farthest depth, m.
    :returns: ``(K,)`` bool.
    """
    p = points_scanner
    z = p[:, 2]
    return ((z >= standoff_min) & (z <= standoff_max) & (np.abs(p[:, 0]) <= z * tan_u)
            & (np.abs(p[:, 1]) <= z * tan_v))


def stereo_visible(scene: Any, start: np.ndarray, normal: np.ndarray,
                   cameras: Sequence[np.ndarray]) -> Tuple[np.ndarray, int]:
    """Apply the stereo rule: which surface points both cameras face and see unoccluded.

    First the face test on both cameras (the camera lies on the side the normal points
    to), then one Embree occlusion query per camera along the segment point -> camera
    (:data:`~.raycast.SEGMENT_TFAR`), the second camera only for the points the first one
    sees. The arithmetic is done in the dtype of ``start`` (float32 in the laser).

    :param scene: an object with embreex's ``run`` (a :class:`~.raycast.RayScene`).
    :param start: ``(m, 3)`` surface points moved :data:`SURFACE_EPS` off the surface
        along ``normal``, m.
    :param normal: ``(m, 3)`` unit surface normals facing the sensor.
    :param cameras: the two camera centres, each ``(3,)`` or ``(m, 3)`` (one per point), m.
    :returns: ``(indices into start of the points both cameras see, occlusion rays cast)``.
    """
    vecs = []
    facing = None
    for cam in cameras:
        vec = np.subtract(cam, start)                                # point -> camera
        f = vec[:, 0] * normal[:, 0]
        f += vec[:, 1] * normal[:, 1]
        f += vec[:, 2] * normal[:, 2]
        facing = f > 0.0 if facing is None else facing & (f > 0.0)
        vecs.append(vec)
    sel = np.flatnonzero(facing)
    m = start.shape[0]
    rays = 0
    for vec in vecs:
        if sel.shape[0] == 0:
            break
        if sel.shape[0] == m:
            s_start, s_vec = start, vec
        else:
            s_start, s_vec = np.take(start, sel, axis=0), np.take(vec, sel, axis=0)
        occ = scene.run(np.ascontiguousarray(s_start, np.float32),
                        np.ascontiguousarray(s_vec, np.float32), dists=SEGMENT_TFAR,
                        query='OCCLUDED')
        rays += int(s_start.shape[0])
        free = np.asarray(occ) < 0
        if not np.all(free):
            sel = sel[free]
    return sel, rays
