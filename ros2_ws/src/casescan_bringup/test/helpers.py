"""Test helpers of casescan_bringup: synthetic casings, clouds and session bags."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np

SMALL = dict(bottom_radius=0.12, height=0.1, cone_angle=math.atan(1 / 8), wall_thickness=0.004)


@dataclass
class SurfaceSampling:
    """Samples of a design surface.

    :ivar points: (N, 3) positions, workpiece frame, m.
    :ivar normals: (N, 3) unit normals pointing away from the material, into free space.
    :ivar theta: (N,) azimuth in [0, 2 pi), rad.
    :ivar z: (N,) height, m.
    """

    points: np.ndarray
    normals: np.ndarray
    theta: np.ndarray
    z: np.ndarray


@dataclass
class AnalyticCone:
    """A thin truncated cone with a constant wall, outer radius ``R0 + z tan(beta)``.

    The report's test casing: written from the cone's formulas here, independent of the
    planner's ``ConeCasing``, with the interface ``casescan_bringup.core.design.DesignCasing``.

    :param bottom_radius: outer radius at z = 0, m.
    :param height: axial height, m.
    :param cone_angle: half-angle beta, rad, 0 <= beta < pi / 2.
    :param wall_thickness: wall thickness normal to the wall, m.
    :raises ValueError: for non-positive sizes or an angle out of range.
    """

    bottom_radius: float
    height: float
    cone_angle: float
    wall_thickness: float

    def __post_init__(self) -> None:
        """Validate the parameters."""
        values = (self.bottom_radius, self.height, self.cone_angle, self.wall_thickness)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f'casing parameters must be finite, got {values}')
        if self.bottom_radius <= 0 or self.height <= 0 or self.wall_thickness <= 0:
            raise ValueError('bottom_radius, height and wall_thickness must be > 0 m, got '
                             f'{self.bottom_radius}, {self.height}, {self.wall_thickness}')
        if not 0 <= self.cone_angle < math.pi / 2:
            raise ValueError(f'cone_angle must be in [0, pi/2) rad, got {self.cone_angle}')
        if self.wall_thickness / math.cos(self.cone_angle) >= self.bottom_radius:
            raise ValueError('wall_thickness must be smaller than the bottom radius')

    def outer_radius(self, z: Any) -> Any:
        """Outer radius at height ``z`` (m, scalar or array), m."""
        return self.bottom_radius + np.asarray(z, dtype=float) * math.tan(self.cone_angle)

    def inner_radius(self, z: Any) -> Any:
        """Inner radius at height ``z``: the outer one less the wall measured radially, m."""
        return self.outer_radius(z) - self.wall_thickness / math.cos(self.cone_angle)

    def design_thickness(self, theta: Any, z: Any) -> Any:
        """Constant wall thickness, broadcast to the shape of ``theta`` and ``z``, m."""
        return np.full(np.broadcast(np.asarray(theta), np.asarray(z)).shape,
                       float(self.wall_thickness))

    def sample_surface(self, surface: str, spacing: float = 0.001) -> SurfaceSampling:
        """Sample the outer or inner wall on rings ``spacing`` apart along the generatrix.

        Each ring holds ``ceil(2 pi r / spacing)`` equally spaced points, so the samples are
        close to uniform in area (each stands for about ``spacing**2`` of surface).

        :param surface: ``'outer'`` or ``'inner'``.
        :param spacing: sample spacing, m, > 0.
        :raises ValueError: for another surface name or a bad spacing.
        """
        if surface not in ('outer', 'inner'):
            raise ValueError(f"surface must be 'outer' or 'inner', got {surface!r}")
        if not (math.isfinite(spacing) and spacing > 0):
            raise ValueError(f'spacing must be > 0 m, got {spacing}')
        beta = self.cone_angle
        slant = self.height / math.cos(beta)
        rows = max(1, int(math.ceil(slant / spacing)))
        z_rows = (np.arange(rows) + 0.5) * (self.height / rows)
        radius_fn = self.outer_radius if surface == 'outer' else self.inner_radius
        r_rows = radius_fn(z_rows)
        counts = np.ceil(2 * math.pi * r_rows / spacing).astype(np.int64)
        row_of = np.repeat(np.arange(rows), counts)
        starts = np.cumsum(counts) - counts
        k = np.arange(counts.sum()) - starts[row_of]
        theta = (k + 0.5 * (row_of % 2)) * (2 * math.pi / counts[row_of])
        z = z_rows[row_of]
        r = r_rows[row_of]
        points = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
        sign = 1.0 if surface == 'outer' else -1.0
        normals = sign * np.column_stack([math.cos(beta) * np.cos(theta),
                                          math.cos(beta) * np.sin(theta),
                                          np.full_like(theta, -math.sin(beta))])
        return SurfaceSampling(points, normals, theta, z)


def small_cone() -> AnalyticCone:
    """Make a small cone (R0 0.12 m, H 0.1 m, beta atan(1/8), 4 mm wall), fast to sample."""
    return AnalyticCone(**SMALL)


@dataclass
class PocketCone(AnalyticCone):
    """Cone with one chemically milled pocket on the outer wall (thinner wall in a patch).

    :param pocket_depth: material removed from the outer wall inside the pocket, m.
    :param theta_range: pocket azimuth range, rad.
    :param z_range: pocket height range, m.
    """

    pocket_depth: float = 0.0015
    theta_range: tuple[float, float] = (1.0, 2.0)
    z_range: tuple[float, float] = (0.03, 0.07)

    def _in_pocket(self, theta: Any, z: Any) -> np.ndarray:
        t = np.mod(np.asarray(theta, dtype=float), 2 * math.pi)
        z = np.asarray(z, dtype=float)
        return ((t >= self.theta_range[0]) & (t < self.theta_range[1])
                & (z >= self.z_range[0]) & (z < self.z_range[1]))

    def design_thickness(self, theta: Any, z: Any) -> np.ndarray:
        """Nominal wall, less the pocket depth inside the pocket, m."""
        base = super().design_thickness(theta, z)
        return base - self.pocket_depth * self._in_pocket(theta, z)

    def sample_surface(self, surface: str, spacing: float = 0.001) -> SurfaceSampling:
        """Sample the walls, with the pocket floor on the outer wall."""
        s = super().sample_surface(surface, spacing)
        if surface == 'outer':
            inset = self.pocket_depth * self._in_pocket(s.theta, s.z) / math.cos(self.cone_angle)
            r = np.hypot(s.points[:, 0], s.points[:, 1]) - inset
            s.points = np.column_stack([r * np.cos(s.theta), r * np.sin(s.theta), s.z])
        return s


def cloud_msg(points: np.ndarray, frame: str = 'workpiece', stamp_ns: int = 0,
              ring: Optional[np.ndarray] = None) -> Any:
    """Make an rclpy sensor_msgs/PointCloud2 with x, y, z, intensity float32 and ring uint16."""
    from sensor_msgs.msg import PointCloud2, PointField

    n = len(points)
    rec = np.zeros(n, dtype=[('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('intensity', '<f4'),
                             ('ring', '<u2')])
    rec['x'], rec['y'], rec['z'] = points[:, 0], points[:, 1], points[:, 2]
    rec['intensity'] = 1.0
    rec['ring'] = 0 if ring is None else ring
    msg = PointCloud2()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 10**9)
    msg.height, msg.width = 1, n
    msg.fields = [PointField(name=nm, offset=off, datatype=dt, count=1) for nm, off, dt in
                  (('x', 0, 7), ('y', 4, 7), ('z', 8, 7), ('intensity', 12, 7),
                   ('ring', 16, 4))]
    msg.is_bigendian = False
    msg.point_step = rec.dtype.itemsize
    msg.row_step = msg.point_step * n
    msg.data = rec.tobytes()
    msg.is_dense = True
    return msg


def plan_msg(casing: dict, n_rings: int = 2, per_ring: int = 12) -> Any:
    """Make an rclpy casescan_msgs/ScanPlan: rings of poses around the casing."""
    from casescan_msgs.msg import ScanPlan, ScanRing
    from geometry_msgs.msg import Pose

    plan = ScanPlan()
    plan.header.frame_id = 'workpiece'
    plan.method = 'model'
    for key, value in casing.items():
        setattr(plan.casing, key, value)
    plan.speed, plan.adjust_time = 0.04, 0.5
    for i in range(n_rings):
        z = (i + 0.5) * casing['height'] / n_rings
        ring = ScanRing(index=i, surface=0, height=z, radius=0.1, path_radius=0.4,
                        deflection_angle=2 * math.pi / per_ring, postures=per_ring,
                        first_pose=i * per_ring, pose_count=per_ring)
        plan.rings.append(ring)
        for k in range(per_ring):
            a = 2 * math.pi * k / per_ring
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = 0.42 * math.cos(a), \
                0.42 * math.sin(a), z
            pose.orientation.w = 1.0
            plan.poses.append(pose)
            plan.segment_kinds.append(0 if k else 2)
            plan.trigger.append(bool(k))
            plan.ring_index.append(i)
    plan.scan_length, plan.rise_length, plan.path_length = 5.0, 0.1, 5.1
    plan.posture_count = n_rings * per_ring
    plan.estimated_duration = plan.path_length / plan.speed + plan.posture_count * 0.5
    return plan


def write_session_bag(path: Path, points: np.ndarray, casing: dict, *, close: bool = True,
                      clouds: int = 5, extra_bad_cloud: bool = False) -> dict[str, int]:
    """Write a session bag as the recorder would (raw CDR via BagWriter).

    :returns: messages written per topic.
    """
    from casescan_msgs.msg import ScanProgress
    from rclpy.serialization import serialize_message

    from casescan_bringup.core.bag import SESSION_TOPICS, BagWriter, make_typestore

    share = Path(__file__).resolve().parents[2] / 'casescan_msgs' / 'msg'
    store = make_typestore([('casescan_msgs', share)])
    writer = BagWriter(path, SESSION_TOPICS, store, flush_period=0.05)
    writer.open()
    t = 1_000_000_000
    writer.write('scan_plan', t, serialize_message(plan_msg(casing)))
    for k, part in enumerate(np.array_split(points, clouds)):
        t += 10_000_000
        writer.write('points', t, serialize_message(cloud_msg(part, stamp_ns=t)))
        status = ScanProgress(state=1, pose_index=k, pose_count=24, sim_time=0.5 * (k + 1),
                              points=int(len(part)), tracking_losses=0, collisions=0)
        writer.write('sim/status', t, serialize_message(status))
    if extra_bad_cloud:
        bad = cloud_msg(points[:10])
        bad.width = 20  # declares more points than its data holds
        writer.write('points', t + 1, serialize_message(bad))
    if close:
        writer.close()
    else:
        writer.flush()
    return dict(writer.counts)
