"""Embree ray casting on triangle meshes through ``embreex`` (ROS-free).

One wrapper for every numpy/embreex user: the laser's ``embreex`` backend
(:mod:`.laser`), the coverage estimate's surface grid (:mod:`.coverage_estimate`) and the
tracker-occlusion estimate (:mod:`.occlusion`). A :class:`RayScene` holds one or more
meshes (geometry ``k`` = mesh ``k``), builds the BVH in its constructor (embreex would
build it lazily on the first query, inside whatever is being timed), and answers
closest-hit and occlusion queries. :meth:`RayScene.run` is embreex's own query, for
callers that need the raw result (geometry ids, the filters of the laser).

Arrays are float32 when they reach Embree; positions in the frame of the meshes, m.
"""
from __future__ import annotations

from typing import Any, Sequence, Tuple

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from casescan_scanner_sim.errors import RayCastError

#: Ray parameter at which segment queries end: a segment ``start -> end`` is cast along the
#: unnormalised vector ``end - start`` with ``tfar`` just below 1, so it stops just short of
#: its end point (a camera centre, a scanner position).
SEGMENT_TFAR = 1.0 - 1e-6


def mesh_arrays(mesh: Any, what: str = 'mesh') -> Tuple[np.ndarray, np.ndarray]:
    """Return a mesh's vertices and faces as contiguous float32 / int32 arrays, checked.

    :param mesh: ``trimesh.Trimesh`` or any object with ``vertices (V, 3)`` and
        ``faces (F, 3)``.
    :param what: name of the mesh in error messages.
    :returns: ``(vertices (V, 3) float32, faces (F, 3) int32)``.
    :raises RayCastError: on a missing attribute, wrong shapes, no face, non-finite
        vertices or face indices outside the vertex list.
    """
    try:
        vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
        faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    except AttributeError:
        raise RayCastError(f'{what} must be a mesh with vertices and faces '
                           f'(trimesh.Trimesh), got {type(mesh).__name__}') from None
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 \
            or faces.shape[1] != 3 or len(faces) == 0:
        raise RayCastError(f'{what} must have (V, 3) vertices and at least one (F, 3) face, '
                           f'got vertices {vertices.shape} and faces {faces.shape}')
    if not np.all(np.isfinite(vertices)):
        raise RayCastError(f'{what} has non-finite vertices')
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise RayCastError(f'{what} has face indices outside [0, {len(vertices)})')
    return vertices, faces


class RayScene:
    """Embree scene of triangle meshes with closest-hit and occlusion queries.

    :param geometries: ``(vertices (V, 3), faces (F, 3))`` per mesh, as returned by
        :func:`mesh_arrays`; geometry id ``k`` is ``geometries[k]``.
    :raises RayCastError: on an empty list.
    """

    def __init__(self, geometries: Sequence[Tuple[np.ndarray, np.ndarray]]) -> None:
        """Build the scene and commit its BVH."""
        if len(geometries) == 0:
            raise RayCastError('a ray scene needs at least one mesh')
        self.scene = rtcore_scene.EmbreeScene()
        self._geometries = [TriangleMesh(self.scene, np.ascontiguousarray(v, np.float32),
                                         np.ascontiguousarray(f, np.int32))
                            for v, f in geometries]
        #: triangles in the scene
        self.n_triangles = int(sum(len(f) for _, f in geometries))
        # embreex commits (builds the BVH) lazily on the first query: do it now
        self.scene.run(np.zeros((1, 3), np.float32), np.array([[0.0, 0.0, 1.0]], np.float32))

    @classmethod
    def of_meshes(cls, *meshes: Any) -> 'RayScene':
        """Scene of meshes (checked with :func:`mesh_arrays`, named ``mesh 0``, ...).

        :param meshes: the meshes, geometry ids in this order.
        :returns: the scene.
        :raises RayCastError: on a bad mesh.
        """
        names = ['mesh'] if len(meshes) == 1 else [f'mesh {k}' for k in range(len(meshes))]
        return cls([mesh_arrays(m, n) for m, n in zip(meshes, names)])

    def run(self, *args: Any, **kwargs: Any) -> Any:
        """Embreex's raw query ``EmbreeScene.run`` (same arguments and result)."""
        return self.scene.run(*args, **kwargs)

    def first_hit(self, origins: np.ndarray, directions: np.ndarray, tmax: np.ndarray
                  ) -> Tuple[np.ndarray, np.ndarray]:
        """Closest hit along each ray.

        :param origins: ``(N, 3)`` m.
        :param directions: ``(N, 3)`` unit directions.
        :param tmax: ``(N,)`` largest distance, m.
        :returns: ``(t (N,) with inf on a miss, geometric normal (N, 3) unnormalised)``.
        """
        if len(origins) == 0:
            return np.zeros(0), np.zeros((0, 3))
        res = self.scene.run(np.ascontiguousarray(origins, np.float32),
                             np.ascontiguousarray(directions, np.float32),
                             dists=np.ascontiguousarray(tmax, np.float32), output=1)
        t = np.where(res['geomID'] >= 0, res['tfar'].astype(float), np.inf)
        return t, res['Ng'].astype(float)

    def occluded(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Whether the segment ``starts[i] -> ends[i]`` hits a mesh (see :data:`SEGMENT_TFAR`).

        :param starts: ``(N, 3)`` m.
        :param ends: ``(N, 3)`` m.
        :returns: ``(N,)`` bool.
        """
        if len(starts) == 0:
            return np.zeros(0, dtype=bool)
        vec = np.ascontiguousarray(ends - starts, np.float32)
        occ = self.scene.run(np.ascontiguousarray(starts, np.float32), vec,
                             dists=SEGMENT_TFAR, query='OCCLUDED')
        return np.asarray(occ) >= 0
