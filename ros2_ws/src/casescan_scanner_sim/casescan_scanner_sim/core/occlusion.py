"""First estimate of tracking losses: the casing between the tracker and the scanner (ROS-free).

Straight lines from the tracker to the scanner positions along each ring's scan moves,
tested against the casing mesh only (no robot, no scanner body, no working volume), the
casing fixed (the positioner does not turn): :func:`ring_occlusion` for one tracker
position, :func:`occlusion_sweep` for tracker placements around the casing. The full
answer, with robot, positioner and the tracker's working volume, is the cell check
(:mod:`.cell_check`).

Frames: plan and mesh in the workpiece frame, tracker placements in the world; m, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_scanner_sim.core.plan_samples import scan_move_samples
from casescan_scanner_sim.core.raycast import RayScene


@dataclass
class RingOcclusion:
    """Share of a ring's scanner positions hidden from the tracker by the casing itself.

    :param ring: ring index in the plan.
    :param surface: ``'outer'`` or ``'inner'``.
    :param scanner_height: z of the scanner path, m (workpiece frame).
    :param positions: scanner positions tested (along the scan moves, ``step`` apart).
    :param hidden: fraction of them whose straight line to the tracker hits the casing.
    """

    ring: int
    surface: str
    scanner_height: float
    positions: int
    hidden: float


def tracker_in_workpiece(layout: Any, yaw: float = 0.0) -> np.ndarray:
    """Tracker origin in the workpiece frame for a positioner yaw.

    :param layout: cell layout (``tracker``, ``world_from_workpiece``).
    :param yaw: positioner yaw, rad.
    :returns: ``(3,)`` m.
    """
    W = layout.world_from_workpiece(yaw)
    return (tf.invert_transform(W) @ np.r_[np.asarray(layout.tracker)[:3, 3], 1.0])[:3]


def ring_path_positions(plan: Any, ring: int, step: float = 0.01) -> np.ndarray:
    """Scanner positions along the scan moves of one ring, about ``step`` apart.

    :param plan: core scan plan.
    :param ring: ring index.
    :param step: spacing along the moves, m.
    :returns: ``(M, 3)`` positions, workpiece frame, m.
    """
    samples = scan_move_samples(plan, step=step)
    return samples.poses[samples.ring == ring, :3, 3]


def ring_occlusion(plan: Any, mesh: Any, tracker_position: Sequence[float],
                   step: float = 0.01, scene: Optional[RayScene] = None
                   ) -> List[RingOcclusion]:
    """First estimate: straight lines from a fixed tracker to each ring's scanner positions.

    The casing is fixed (the positioner does not turn), only the casing mesh blocks (no
    robot, no scanner body, no working volume).

    :param plan: core scan plan.
    :param mesh: casing mesh, workpiece frame.
    :param tracker_position: ``(3,)`` tracker (camera centre) in the workpiece frame, m.
    :param step: spacing of the tested positions along the scan moves, m.
    :param scene: prebuilt :class:`RayScene` of ``mesh`` (optional).
    :returns: one :class:`RingOcclusion` per ring, in plan order.
    """
    scene = scene or RayScene.of_meshes(mesh)
    eye = np.asarray(tracker_position, dtype=float).reshape(3)
    out = []
    samples = scan_move_samples(plan, step=step)
    for ring in plan.rings:
        P = samples.poses[samples.ring == ring.index, :3, 3]
        if len(P) == 0:
            continue
        hidden = scene.occluded(np.repeat(eye[None], len(P), axis=0), P)
        out.append(RingOcclusion(ring.index, ring.surface, float(ring.scanner_height),
                                 int(len(P)), float(hidden.mean())))
    return out


def occlusion_sweep(plan: Any, mesh: Any, layout: Any, distances: Sequence[float],
                    heights: Sequence[float], azimuths: Sequence[float],
                    step: float = 0.02) -> List[Tuple[float, float, float, List[float]]]:
    """:func:`ring_occlusion` for tracker placements around the casing (casing fixed).

    :param plan: core scan plan.
    :param mesh: casing mesh, workpiece frame.
    :param layout: cell layout (places the workpiece in the world).
    :param distances: horizontal tracker distances from the casing axis, m.
    :param heights: tracker heights above the floor (world z), m.
    :param azimuths: world azimuths of the tracker about the casing axis, rad.
    :param step: spacing of the tested positions, m.
    :returns: ``(distance, height, azimuth, [hidden fraction per ring])`` per placement.
    """
    scene = RayScene.of_meshes(mesh)
    W = layout.world_from_workpiece(0.0)
    axis = W[:3, 3]
    Winv = tf.invert_transform(W)
    rows = []
    for d in distances:
        for h in heights:
            for a in azimuths:
                eye_w = np.array([axis[0] + d * math.cos(a), axis[1] + d * math.sin(a), h, 1.0])
                eye = (Winv @ eye_w)[:3]
                occ = ring_occlusion(plan, mesh, eye, step, scene)
                rows.append((float(d), float(h), float(a), [o.hidden for o in occ]))
    return rows
