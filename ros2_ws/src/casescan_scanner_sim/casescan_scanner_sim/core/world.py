"""PyBullet world of the scanning cell (DIRECT mode, one client per object), ROS-free.

Bodies (names used in contacts and ray hits): ``'robot'`` (IRB 6700 with the scanner tool;
links ``base_link`` .. ``link_6``, ``flange``, ``tool0``, ``scanner_bracket``,
``scanner``), ``'casing'`` (static concave triangle mesh, workpiece frame), ``'positioner'``
(hexapod base plate, six legs and platform; static for a given ``positioner_pose``),
``'turntable'`` (rotary table, fixture bars and posts; turns with the positioner yaw
together with the casing), ``'floor'``, ``'tracker'`` (camera bar on a tripod) and one body
per obstacle of the cell, under the obstacle's name (a box, or a mesh loaded from its file;
static; it blocks the robot and the tracker's lines of sight).

The robot is kinematic: :meth:`SimWorld.set_joints` places it, nothing is stepped. Poses
returned by :meth:`SimWorld.scanner_pose` come from the double-precision OPW forward
kinematics (Bullet itself stores link frames in single precision, about 1e-7 m).
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import trimesh

from casescan_planner.core import transforms as tf

from casescan_planner.core.cell import CellLayout
from casescan_scanner_sim.core.native_output import drop_native_lines
from casescan_scanner_sim.core.kinematics import OPWKinematics
from casescan_scanner_sim.core.robot_model import (DEFAULT_SCANNER_MOUNT, JOINT_NAMES,
                                                   URDF_ROBOT_SCANNER, build_urdf, urdf_dir)
from casescan_scanner_sim.errors import WorldError

#: What PyBullet prints from C into every log: its build time on import (stderr) and
#: ``argv[0]=`` on every connect (stdout). Dropped at the file-descriptor level.
PYBULLET_BANNERS = (r'pybullet build time: ', r'argv\[0\]=')

with drop_native_lines(PYBULLET_BANNERS):
    import pybullet
    from pybullet_utils import bullet_client

#: Rays per ``rayTestBatch`` call (Bullet's limit is 16,384 and it drops the last ray of a
#: full batch, so stay well below).
RAY_CHUNK = 8000

#: Rigid groups of robot links: links in the same or in neighbouring groups are never
#: checked against each other (they touch by construction).
_ROBOT_GROUPS: Tuple[Tuple[str, ...], ...] = (
    ('base_link',), ('link_1',), ('link_2',), ('link_3',), ('link_4',), ('link_5',),
    ('link_6', 'flange', 'tool0', 'scanner_bracket', 'scanner'))

_COLORS = {'casing': (0.70, 0.72, 0.78, 1.0), 'positioner': (0.30, 0.45, 0.65, 1.0),
           'turntable': (0.45, 0.55, 0.70, 1.0), 'floor': (0.82, 0.82, 0.80, 1.0),
           'tracker': (0.15, 0.15, 0.15, 1.0), 'obstacle': (0.75, 0.55, 0.25, 1.0)}
#: Bodies of every world besides the robot (the obstacles of a cell come after them).
_FIXED_BODIES = ('casing', 'positioner', 'turntable', 'floor', 'tracker')


@dataclass(frozen=True)
class Contact:
    """A pair of bodies closer than the clearance margin (or penetrating).

    :param body_a: body name of the robot side (``'robot'``).
    :param link_a: robot link name.
    :param body_b: other body name (``'casing'``, ``'positioner'``, ``'turntable'``,
        ``'floor'``, ``'tracker'``, an obstacle's name, or ``'robot'`` for self-collision).
    :param distance: signed distance, m (negative = penetration).
    :param point: closest point on ``link_a``, world frame, m, ``(3,)``.
    :param link_b: link name on ``body_b`` (robot links for self-collision, else ``''``).
    """

    body_a: str
    link_a: str
    body_b: str
    distance: float
    point: np.ndarray = field(compare=False)
    link_b: str = ''


@dataclass(frozen=True)
class _Prim:
    kind: str                   # 'box' (size = full extents) or 'cylinder' (radius, length)
    size: Tuple[float, ...]
    T: np.ndarray               # body frame <- shape frame (shape z = cylinder axis)


def _segment_frame(a: np.ndarray, b: np.ndarray) -> Tuple[np.ndarray, float]:
    """Frame at the midpoint of ``a``-``b`` with z along the segment, and its length."""
    d = b - a
    length = float(np.linalg.norm(d))
    z = d / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, (a + b) / 2.0
    return T, length


def decimate_mesh(mesh: trimesh.Trimesh, spacing: float) -> trimesh.Trimesh:
    """Vertex-clustering decimation: merge vertices on a grid of cell ``spacing``.

    Good enough for a collision copy of a large scanned or finely meshed part: the surface
    moves by at most ``spacing * sqrt(3) / 2``.

    :param mesh: input mesh.
    :param spacing: grid cell size, m (> 0).
    :returns: decimated mesh (degenerate and duplicate faces removed).
    :raises WorldError: on a non-positive spacing or an empty result.
    """
    if not (math.isfinite(spacing) and spacing > 0.0):
        raise WorldError(f'collision_spacing must be > 0 m, got {spacing}')
    v = np.asarray(mesh.vertices, dtype=float)
    keys = np.floor((v - v.min(axis=0)) / spacing).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    counts = np.bincount(inv)
    verts = np.zeros((counts.size, 3))
    np.add.at(verts, inv, v)
    verts /= counts[:, None]
    faces = inv[np.asarray(mesh.faces)]
    good = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & \
        (faces[:, 0] != faces[:, 2])
    faces = faces[good]
    if faces.shape[0] == 0:
        raise WorldError(f'collision_spacing {spacing} m removes every triangle of the mesh')
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    faces = faces[np.sort(first)]
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


#: Largest casing collision mesh handed to PyBullet (faces). ``createCollisionShape`` fails
#: with "Number of indices exceeds the maximum" between 150,000 faces (loads) and 180,000
#: (fails), measured with the paper casing; larger meshes get a decimated collision copy
#: (:func:`fit_collision_mesh`) while the laser keeps the full mesh.
MAX_COLLISION_FACES = 150_000


def fit_collision_mesh(mesh: trimesh.Trimesh, max_faces: int, max_error: float
                       ) -> Tuple[trimesh.Trimesh, float]:
    """Decimate ``mesh`` (vertex clustering) until it has at most ``max_faces`` faces.

    The grid cell starts at the mesh's median edge length (long edges, such as those of a
    ruled inner wall, do not inflate it) and grows by 25 % per step.

    :param mesh: input mesh, m.
    :param max_faces: face budget.
    :param max_error: largest allowed surface displacement ``spacing * sqrt(3) / 2``, m.
    :returns: the decimated mesh and its grid spacing, m.
    :raises WorldError: when the budget needs a displacement above ``max_error``.
    """
    spacing = float(np.median(mesh.edges_unique_length))
    while True:
        if spacing * math.sqrt(3.0) / 2.0 > max_error:
            raise WorldError(f'the casing mesh ({len(mesh.faces)} faces) cannot be decimated '
                             f'to {max_faces} faces for collision checks within '
                             f'{max_error * 1000:.1f} mm (half the clearance margin)')
        out = decimate_mesh(mesh, spacing)
        if len(out.faces) <= max_faces:
            return out, spacing
        spacing *= 1.25


def load_obstacle_mesh(path: str, units: str, sha256: str = '') -> trimesh.Trimesh:
    """Read the mesh of an obstacle (in its own frame, m).

    :param path: mesh file (STL, OBJ, PLY, ...).
    :param units: ``'m'`` or ``'mm'`` (the file's length unit).
    :param sha256: the hash the cell description recorded ('' = do not check).
    :returns: the mesh in m.
    :raises WorldError: when the file is unreadable, not a mesh, too large, or changed since
        the cell was read.
    """
    from casescan_planner.core.cell import MESH_UNITS
    from casescan_planner.core.identity import hash_file
    try:
        if sha256 and hash_file(path) != sha256:
            raise WorldError(f'obstacle mesh {path} changed since the cell file was read '
                             '(its hash differs): load the cell file again')
        mesh = trimesh.load(path, force='mesh', process=True)
    except OSError as exc:
        raise WorldError(f'cannot read obstacle mesh {path}: {exc}') from exc
    except WorldError:
        raise
    except Exception as exc:  # trimesh raises many types on garbage input
        raise WorldError(f'cannot read obstacle mesh {path}: {type(exc).__name__}: '
                         f'{exc}') from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise WorldError(f'obstacle mesh {path} holds no triangles')
    if len(mesh.faces) > MAX_COLLISION_FACES:
        raise WorldError(f'obstacle mesh {path} has {len(mesh.faces)} faces, at most '
                         f'{MAX_COLLISION_FACES} fit a collision shape: simplify it')
    if units not in MESH_UNITS:
        raise WorldError(f"obstacle mesh units must be one of {list(MESH_UNITS)}, got "
                         f'{units!r}')
    mesh.apply_scale(MESH_UNITS[units])
    return mesh


class SimWorld:
    """The cell in one PyBullet DIRECT client.

    :param layout: cell layout (robot base, positioner, tracker, scanner mount, margin).
    :param casing_mesh: casing mesh in the workpiece frame, m.
    :param collision_spacing: if given, the collision copy of the casing is decimated to
        this vertex spacing (m); the mesh is used as is otherwise.
    :raises WorldError: when the mesh is empty or PyBullet refuses a body.
    """

    def __init__(self, layout: CellLayout, casing_mesh: trimesh.Trimesh, *,
                 collision_spacing: Optional[float] = None) -> None:
        """Connect a DIRECT client and build every body."""
        if not isinstance(layout, CellLayout):
            raise WorldError(f'layout must be a CellLayout, got {type(layout).__name__}')
        if not isinstance(casing_mesh, trimesh.Trimesh) or len(casing_mesh.faces) == 0:
            raise WorldError('casing_mesh must be a non-empty trimesh.Trimesh')
        self.layout = layout
        self.kin = OPWKinematics()
        with drop_native_lines(PYBULLET_BANNERS):
            self._p: Optional[bullet_client.BulletClient] = \
                bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self._ids: Dict[str, int] = {}
        self._names: Dict[int, str] = {}
        try:
            self._build_robot()
            self._build_floor()
            self._build_positioner()
            self._build_casing(casing_mesh, collision_spacing)
            self._build_tracker()
            self._build_obstacles()
        except Exception:
            self.close()
            raise
        self._q = np.zeros(6)
        self._yaw = float(layout.yaw)
        self.set_positioner_yaw(self._yaw)
        self.set_joints(self._q)

    # ------------------------------------------------------------------ building
    @property
    def client(self) -> bullet_client.BulletClient:
        """Return the PyBullet client, connected in DIRECT mode.

        :raises WorldError: after :meth:`close`.
        """
        if self._p is None:
            raise WorldError('the world is closed')
        return self._p

    def _register(self, name: str, body: int) -> None:
        if body < 0:
            raise WorldError(f'PyBullet refused the {name} body')
        self._ids[name] = body
        self._names[body] = name

    def _build_robot(self) -> None:
        p = self.client
        mount = self.layout.scanner_mount
        self._tmpdir: Optional[tempfile.TemporaryDirectory] = None
        if np.allclose(mount, DEFAULT_SCANNER_MOUNT, atol=1e-12):
            path = urdf_dir() / URDF_ROBOT_SCANNER
        else:
            self._tmpdir = tempfile.TemporaryDirectory(prefix='casescan_urdf_')
            path = Path(self._tmpdir.name) / 'robot.urdf'
            path.write_text(build_urdf(mount))
        #: The URDF text loaded into PyBullet (the robot description of the scene, /tf).
        self.urdf = path.read_text()
        pos, quat = tf.pose_from_matrix(self.layout.robot_base)
        body = p.loadURDF(str(path), basePosition=pos.tolist(), baseOrientation=quat.tolist(),
                          useFixedBase=True)
        self._register('robot', body)
        self.link_index: Dict[str, int] = {'base_link': -1}
        joint_by_name = {}
        for i in range(p.getNumJoints(body)):
            info = p.getJointInfo(body, i)
            self.link_index[info[12].decode()] = i
            joint_by_name[info[1].decode()] = i
        self.link_names: Dict[int, str] = {v: k for k, v in self.link_index.items()}
        self._joints = [joint_by_name[n] for n in JOINT_NAMES]
        # Links with geometry and the self-collision pairs (groups two or more apart).
        group_of = {name: g for g, names in enumerate(_ROBOT_GROUPS) for name in names}
        shaped = [n for n in self.link_index if p.getCollisionShapeData(body,
                                                                        self.link_index[n])]
        self._self_pairs: List[Tuple[int, int]] = []
        for i, a in enumerate(shaped):
            for b in shaped[i + 1:]:
                if abs(group_of[a] - group_of[b]) >= 2:
                    self._self_pairs.append((self.link_index[a], self.link_index[b]))
        for i in range(-1, p.getNumJoints(body)):
            p.setCollisionFilterGroupMask(body, i, 1, 1)

    def _compound(self, name: str, prims: Sequence[_Prim], pose: np.ndarray,
                  color: str = '') -> None:
        p = self.client
        kinds, radii, half, lengths, poss, orns = [], [], [], [], [], []
        for prim in prims:
            pos, quat = tf.pose_from_matrix(prim.T)
            if prim.kind == 'box':
                kinds.append(pybullet.GEOM_BOX)
                half.append([s / 2.0 for s in prim.size])
                radii.append(0.0)
                lengths.append(0.0)
            else:
                kinds.append(pybullet.GEOM_CYLINDER)
                half.append([0.0, 0.0, 0.0])
                radii.append(prim.size[0])
                lengths.append(prim.size[1])
            poss.append(pos.tolist())
            orns.append(quat.tolist())
        col = p.createCollisionShapeArray(shapeTypes=kinds, radii=radii, halfExtents=half,
                                          lengths=lengths, collisionFramePositions=poss,
                                          collisionFrameOrientations=orns)
        vis = p.createVisualShapeArray(shapeTypes=kinds, radii=radii, halfExtents=half,
                                       lengths=lengths, visualFramePositions=poss,
                                       visualFrameOrientations=orns,
                                       rgbaColors=[list(_COLORS[color or name])]
                                       * len(kinds))
        pos, quat = tf.pose_from_matrix(pose)
        body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col,
                                 baseVisualShapeIndex=vis, basePosition=pos.tolist(),
                                 baseOrientation=quat.tolist())
        self._register(name, body)

    def _build_floor(self) -> None:
        T = np.eye(4)
        T[2, 3] = -0.01
        self._compound('floor', [_Prim('box', (12.0, 12.0, 0.02), T)], np.eye(4))

    def _build_positioner(self) -> None:
        lay = self.layout
        g = lay.positioner
        base = lay.positioner_base
        inv_base = tf.invert_transform(base)
        top = inv_base @ lay.hexapod_top()          # base <- nominal top face (with pose6)
        prims = []
        T = np.eye(4)
        T[2, 3] = g.base_thickness / 2.0
        prims.append(_Prim('cylinder', (g.base_radius, g.base_thickness), T))
        # Platform (moving plate) under the turntable.
        T = top.copy()
        T[:3, 3] = top[:3, 3] - top[:3, 2] * (g.table_thickness + g.platform_thickness / 2.0)
        prims.append(_Prim('cylinder', (g.platform_radius, g.platform_thickness), T))
        plat_bottom = top[:3, 3] - top[:3, 2] * (g.table_thickness + g.platform_thickness)
        rb = g.base_radius - 1.5 * g.leg_radius
        rp = g.platform_radius - 1.5 * g.leg_radius
        for k in range(3):
            for side in (-1.0, 1.0):
                ab = math.radians(120.0 * k) + side * g.leg_spread
                ap = math.radians(120.0 * k + side * 60.0) - side * g.leg_spread
                a = np.array([rb * math.cos(ab), rb * math.sin(ab), g.base_thickness])
                local = np.array([rp * math.cos(ap), rp * math.sin(ap), 0.0])
                b = plat_bottom + top[:3, :3] @ local
                Ts, length = _segment_frame(a, b)
                prims.append(_Prim('cylinder', (g.leg_radius, length), Ts))
        self._compound('positioner', prims, base)

    def _build_casing(self, mesh: trimesh.Trimesh, spacing: Optional[float]) -> None:
        p = self.client
        self._casing_mesh = mesh
        col_mesh = decimate_mesh(mesh, spacing) if spacing is not None else mesh
        if len(col_mesh.faces) > MAX_COLLISION_FACES:
            col_mesh, spacing = fit_collision_mesh(mesh, MAX_COLLISION_FACES,
                                                   self.layout.clearance / 2.0)
        #: vertex spacing (m) of the decimated collision copy, ``None`` = the mesh as is
        self.collision_spacing = spacing
        self._collision_mesh = col_mesh
        v = np.asarray(col_mesh.vertices, dtype=float)
        f = np.asarray(col_mesh.faces, dtype=np.int64).reshape(-1)
        col = p.createCollisionShape(pybullet.GEOM_MESH, vertices=v.tolist(),
                                     indices=f.astype(int).tolist(),
                                     flags=pybullet.GEOM_FORCE_CONCAVE_TRIMESH)
        if col < 0:
            raise WorldError('PyBullet refused the casing collision mesh')
        vis = p.createVisualShape(pybullet.GEOM_MESH, vertices=v.tolist(),
                                  indices=f.astype(int).tolist(),
                                  rgbaColor=list(_COLORS['casing']))
        body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col,
                                 baseVisualShapeIndex=vis)
        self._register('casing', body)
        g = self.layout.positioner
        fixture_h = float(self.layout.workpiece_on_positioner[2, 3])
        prims = []
        T = np.eye(4)
        T[2, 3] = -g.table_thickness / 2.0
        prims.append(_Prim('cylinder', (g.table_radius, g.table_thickness), T))
        if fixture_h > g.fixture_bar_thickness + 1e-6:
            span = 2.0 * g.fixture_radius + g.fixture_post
            for ang in (0.0, math.pi / 2.0):
                T = np.eye(4)
                T[:3, :3] = tf.rot_z(ang)
                T[2, 3] = g.fixture_bar_thickness / 2.0
                prims.append(_Prim('box', (span, g.fixture_bar, g.fixture_bar_thickness), T))
            post_h = fixture_h - g.fixture_bar_thickness
            for k in range(4):
                ang = k * math.pi / 2.0
                T = np.eye(4)
                T[:3, 3] = (g.fixture_radius * math.cos(ang), g.fixture_radius * math.sin(ang),
                            g.fixture_bar_thickness + post_h / 2.0)
                prims.append(_Prim('box', (g.fixture_post, g.fixture_post, post_h), T))
        self._compound('turntable', prims, self.layout.turntable_top(0.0))

    def _build_tracker(self) -> None:
        lay = self.layout
        g = lay.tracker_body
        Tt = lay.tracker
        inv = tf.invert_transform(Tt)
        prims = []
        T = np.eye(4)
        T[2, 3] = -g.bar_depth / 2.0
        prims.append(_Prim('box', (g.bar_length, g.bar_height, g.bar_depth), T))
        # Mast from the back of the bar straight down, then three legs to the floor.
        mount = Tt[:3, 3] - Tt[:3, 2] * g.bar_depth
        head = mount - np.array([0.0, 0.0, g.bar_height / 2.0 + 0.05])
        hub_z = max(head[2] * 0.45, 0.3)
        hub = np.array([head[0], head[1], hub_z])
        segs = [(mount, head), (head, hub)]
        for k in range(3):
            ang = 2.0 * math.pi * k / 3.0
            foot = np.array([hub[0] + g.tripod_radius * math.cos(ang),
                             hub[1] + g.tripod_radius * math.sin(ang), 0.0])
            segs.append((hub, foot))
        for a, b in segs:
            if np.linalg.norm(b - a) < 1e-6:
                continue
            Ts, length = _segment_frame(a, b)
            prims.append(_Prim('cylinder', (g.leg_radius, length), inv @ Ts))
        self._compound('tracker', prims, Tt)

    def _build_obstacles(self) -> None:
        """One static body per obstacle of the cell: a box, or a mesh from its file."""
        p = self.client
        self.obstacle_names: Tuple[str, ...] = tuple(o.name for o in self.layout.obstacles)
        for o in self.layout.obstacles:
            if not o.is_mesh:
                self._compound(o.name, [_Prim('box', tuple(o.size), np.eye(4))], o.pose,
                               color='obstacle')
                continue
            mesh = load_obstacle_mesh(o.mesh, o.units, o.mesh_sha256)
            v = np.asarray(mesh.vertices, dtype=float)
            f = np.asarray(mesh.faces, dtype=np.int64).reshape(-1).astype(int).tolist()
            col = p.createCollisionShape(pybullet.GEOM_MESH, vertices=v.tolist(), indices=f,
                                         flags=pybullet.GEOM_FORCE_CONCAVE_TRIMESH)
            if col < 0:
                raise WorldError(f'PyBullet refused the mesh of obstacle {o.name!r} '
                                 f'({o.mesh}, {len(mesh.faces)} faces)')
            vis = p.createVisualShape(pybullet.GEOM_MESH, vertices=v.tolist(), indices=f,
                                      rgbaColor=list(_COLORS['obstacle']))
            pos, quat = tf.pose_from_matrix(o.pose)
            self._register(o.name, p.createMultiBody(
                baseMass=0.0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                basePosition=pos.tolist(), baseOrientation=quat.tolist()))

    # ------------------------------------------------------------------ state
    @property
    def body_names(self) -> Dict[int, str]:
        """Map of PyBullet body id -> body name."""
        return dict(self._names)

    def body_id(self, name: str) -> int:
        """Return the PyBullet id of a named body.

        :param name: body name.
        :returns: body unique id.
        :raises WorldError: for an unknown name.
        """
        if name not in self._ids:
            raise WorldError(f'unknown body {name!r}; bodies: {sorted(self._ids)}')
        return self._ids[name]

    @property
    def joints(self) -> np.ndarray:
        """Current joint values, rad, ``(6,)``."""
        return self._q.copy()

    @property
    def positioner_yaw(self) -> float:
        """Current turntable yaw, rad."""
        return self._yaw

    def set_joints(self, q: Sequence[float]) -> None:
        """Place the robot.

        :param q: joint values, rad, ``(6,)``.
        :raises WorldError: on a wrong shape or non-finite values.
        """
        qa = np.asarray(q, dtype=float)
        if qa.shape != (6,) or not np.all(np.isfinite(qa)):
            raise WorldError(f'joint values must be 6 finite numbers (rad), got {q!r}')
        p = self.client
        rid = self._ids['robot']
        for j, v in zip(self._joints, qa):
            p.resetJointState(rid, j, float(v))
        self._q = qa.copy()

    def set_positioner_yaw(self, yaw: float) -> None:
        """Turn the turntable (fixture and casing move with it).

        :param yaw: rad.
        :raises WorldError: on a non-finite value.
        """
        if not math.isfinite(float(yaw)):
            raise WorldError(f'positioner yaw must be finite, got {yaw!r}')
        p = self.client
        T = np.stack([self.layout.world_from_workpiece(yaw), self.layout.turntable_top(yaw)])
        quats = tf.quat_from_matrix(T[:, :3, :3])        # one batched conversion
        for name, Tk, quat in zip(('casing', 'turntable'), T, quats):
            p.resetBasePositionAndOrientation(self._ids[name], Tk[:3, 3].tolist(),
                                              quat.tolist())
        self._yaw = float(yaw)

    def world_from_workpiece(self) -> np.ndarray:
        """World <- workpiece at the current yaw.

        :returns: (4, 4).
        """
        return self.layout.world_from_workpiece(self._yaw)

    def scanner_pose(self, q: Optional[Sequence[float]] = None) -> np.ndarray:
        """World pose of the ``scanner`` frame (double-precision FK, not Bullet's).

        :param q: joint values (rad, (6,)); None = the current ones.
        :returns: (4, 4).
        """
        qa = self._q if q is None else np.asarray(q, dtype=float)
        return self.layout.robot_base @ self.kin.forward(qa) @ self.layout.scanner_mount

    def link_pose(self, link: str) -> np.ndarray:
        """World pose of a robot link frame as Bullet has it (single precision).

        :param link: link name.
        :returns: (4, 4).
        :raises WorldError: for an unknown link.
        """
        if link not in self.link_index:
            raise WorldError(f'unknown robot link {link!r}')
        p = self.client
        idx = self.link_index[link]
        if idx < 0:
            pos, quat = p.getBasePositionAndOrientation(self._ids['robot'])
        else:
            st = p.getLinkState(self._ids['robot'], idx, computeForwardKinematics=True)
            pos, quat = st[4], st[5]
        return tf.pose_matrix(pos, quat)

    # ------------------------------------------------------------------ queries
    def check_collisions(self, margin: Optional[float] = None, *,
                         self_collision: bool = True) -> List[Contact]:
        """Robot (and scanner) against the environment and itself, within ``margin``.

        :param margin: clearance, m; None = the layout's clearance.
        :param self_collision: also check non-adjacent robot links against each other.
        :returns: contacts, closest first (one per link pair: the closest point).
        """
        m = self.layout.clearance if margin is None else float(margin)
        if not (math.isfinite(m) and m >= 0.0):
            raise WorldError(f'margin must be >= 0 m, got {margin!r}')
        p = self.client
        rid = self._ids['robot']
        best: Dict[Tuple[str, str, str], Contact] = {}

        def add(body_b: str, pts: Sequence[tuple], self_pair: bool) -> None:
            for c in pts:
                la = self.link_names.get(c[3], str(c[3]))
                lb = self.link_names.get(c[4], str(c[4])) if self_pair else ''
                if body_b == 'floor' and la == 'base_link':
                    continue
                key = (la, body_b, lb)
                d = float(c[8])
                if key not in best or d < best[key].distance:
                    best[key] = Contact('robot', la, body_b, d, np.array(c[5], dtype=float),
                                        lb)

        for name in _FIXED_BODIES + self.obstacle_names:
            add(name, p.getClosestPoints(rid, self._ids[name], m), False)
        if self_collision:
            for a, b in self._self_pairs:
                add('robot', p.getClosestPoints(rid, rid, m, linkIndexA=a, linkIndexB=b), True)
        return sorted(best.values(), key=lambda c: c.distance)

    def ray_test(self, starts: np.ndarray, ends: np.ndarray, *, details: bool = False):
        """First body hit by each segment ``starts[i] -> ends[i]`` (world frame, m).

        :param starts: ``(N, 3)`` segment starts.
        :param ends: ``(N, 3)`` segment ends.
        :param details: also return hit links, fractions and points.
        :returns: ``(hit, hit_body)``: ``(N,)`` bool and ``(N,)`` object array of body names
            (``''`` where nothing is hit); with ``details`` additionally ``hit_link``
            (``(N,)`` object, robot link name or ``''``), ``fraction`` (``(N,)``, NaN where
            no hit) and ``point`` (``(N, 3)``, NaN where no hit).
        :raises WorldError: on mismatched shapes.
        """
        a = np.asarray(starts, dtype=float)
        b = np.asarray(ends, dtype=float)
        if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
            raise WorldError(f'starts and ends must both be (N, 3), got {a.shape}, {b.shape}')
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise WorldError('ray endpoints must be finite')
        n = a.shape[0]
        hit = np.zeros(n, dtype=bool)
        body = np.full(n, '', dtype=object)
        link = np.full(n, '', dtype=object)
        frac = np.full(n, np.nan)
        point = np.full((n, 3), np.nan)
        p = self.client
        rid = self._ids['robot']
        for s in range(0, n, RAY_CHUNK):
            res = p.rayTestBatch(a[s:s + RAY_CHUNK].tolist(), b[s:s + RAY_CHUNK].tolist())
            for k, r in enumerate(res):
                if r[0] < 0:
                    continue
                i = s + k
                hit[i] = True
                body[i] = self._names.get(r[0], str(r[0]))
                if r[0] == rid:
                    link[i] = self.link_names.get(r[1], str(r[1]))
                frac[i] = r[2]
                point[i] = r[3]
        if details:
            return hit, body, link, frac, point
        return hit, body

    # ------------------------------------------------------------------ rendering
    def _camera(self, camera: Optional[dict], width: int, height: int
                ) -> Tuple[List[float], List[float]]:
        p = self.client
        cam = dict(camera or {})
        wp = self.world_from_workpiece()[:3, 3]
        rb = self.layout.robot_base[:3, 3]
        default_target = ((wp + rb) / 2.0 + np.array([0.0, 0.0, 0.5])).tolist()
        fov = float(cam.get('fov', 50.0))
        proj = p.computeProjectionMatrixFOV(fov=fov, aspect=width / height, nearVal=0.1,
                                            farVal=30.0)
        if 'eye' in cam:
            view = p.computeViewMatrix(cameraEyePosition=list(cam['eye']),
                                       cameraTargetPosition=list(cam.get('target',
                                                                         default_target)),
                                       cameraUpVector=list(cam.get('up', (0.0, 0.0, 1.0))))
        else:
            view = p.computeViewMatrixFromYawPitchRoll(
                cameraTargetPosition=list(cam.get('target', default_target)),
                distance=float(cam.get('distance', 5.5)), yaw=float(cam.get('yaw', 35.0)),
                pitch=float(cam.get('pitch', -25.0)), roll=0.0, upAxisIndex=2)
        return list(view), list(proj)

    def render(self, width: int = 960, height: int = 720,
               path_points: Optional[np.ndarray] = None,
               camera: Optional[dict] = None) -> np.ndarray:
        """Software-rendered RGB image of the cell (ER_TINY_RENDERER, needs no screen).

        :param width: image width, px.
        :param height: image height, px.
        :param path_points: optional ``(M, 3)`` world points drawn as a polyline with dots
            (hidden parts fainter, using the depth buffer).
        :param camera: ``{'eye', 'target', 'up', 'fov'}`` or ``{'target', 'distance',
            'yaw', 'pitch', 'fov'}`` (deg); default: an oblique view of the whole cell.
        :returns: ``(height, width, 3)`` uint8.
        """
        from PIL import Image, ImageDraw

        if not (16 <= int(width) <= 4096 and 16 <= int(height) <= 4096):
            raise WorldError(f'image size must be 16..4096 px, got {width} x {height}')
        p = self.client
        view, proj = self._camera(camera, int(width), int(height))
        _, _, rgba, depth, _ = p.getCameraImage(int(width), int(height), viewMatrix=view,
                                                projectionMatrix=proj,
                                                renderer=pybullet.ER_TINY_RENDERER,
                                                lightDirection=[-0.4, -0.6, 1.0],
                                                shadow=0)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(int(height), int(width), 4)[:, :, :3]
        if path_points is None or len(path_points) == 0:
            return rgb.copy()
        pts = np.asarray(path_points, dtype=float).reshape(-1, 3)
        V = np.asarray(view, dtype=float).reshape(4, 4).T      # column-major -> row-major
        P = np.asarray(proj, dtype=float).reshape(4, 4).T
        hom = np.hstack([pts, np.ones((pts.shape[0], 1))]) @ (P @ V).T
        w = hom[:, 3]
        ok = w > 1e-9
        ndc = hom[:, :3] / np.where(ok, w, 1.0)[:, None]
        u = (ndc[:, 0] + 1.0) * 0.5 * width
        v = (1.0 - ndc[:, 1]) * 0.5 * height
        zbuf = np.asarray(depth, dtype=float).reshape(int(height), int(width))
        d_pt = (ndc[:, 2] + 1.0) * 0.5
        ui = np.clip(u.astype(int), 0, int(width) - 1)
        vi = np.clip(v.astype(int), 0, int(height) - 1)
        visible = ok & (d_pt <= zbuf[vi, ui] + 2e-4)
        img = Image.fromarray(rgb.copy())
        draw = ImageDraw.Draw(img)
        for i in range(pts.shape[0] - 1):
            if ok[i] and ok[i + 1]:
                col = (220, 20, 60) if visible[i] and visible[i + 1] else (240, 160, 170)
                draw.line([(u[i], v[i]), (u[i + 1], v[i + 1])], fill=col, width=2)
        for i in np.nonzero(ok)[0]:
            col = (200, 0, 40) if visible[i] else (240, 160, 170)
            draw.ellipse([u[i] - 2, v[i] - 2, u[i] + 2, v[i] + 2], fill=col)
        return np.asarray(img)

    def render_png(self, path: str, width: int = 960, height: int = 720,
                   path_points: Optional[np.ndarray] = None,
                   camera: Optional[dict] = None) -> str:
        """Render the cell (see :meth:`render`) and write a PNG.

        :param path: output file name.
        :param width: px.
        :param height: px.
        :param path_points: optional ``(M, 3)`` world points of a planned path.
        :param camera: camera dict, see :meth:`render`.
        :returns: the path written.
        """
        from PIL import Image

        img = self.render(width, height, path_points, camera)
        out = os.fspath(path)
        Image.fromarray(img).save(out, format='PNG')
        return out

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if self._p is not None:
            try:
                self._p.disconnect()
            except pybullet.error:
                pass
            self._p = None
        tmp = getattr(self, '_tmpdir', None)
        if tmp is not None:
            tmp.cleanup()
            self._tmpdir = None

    def __enter__(self) -> 'SimWorld':
        """Enter the context."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Close on exit."""
        self.close()

    def __del__(self) -> None:
        """Close if the owner forgot to."""
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
