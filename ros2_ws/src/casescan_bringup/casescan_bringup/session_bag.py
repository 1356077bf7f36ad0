"""Read a session bag into the report's inputs, and the report of a bag.

The bag is read with rosbags only (no rosbag2, no ROS graph); a bag left without
``metadata.yaml`` by a killed recorder is recovered first. Messages come out of rosbags as its
own dataclasses with the fields of the message definitions stored in the bag; the
``scan_plan`` message is decoded by the planner's one decoder
(:func:`casescan_planner.conversions.plan_from_msg`) into a
:class:`casescan_planner.core.plan.ScanPlan`, which needs the message packages importable (the
sourced workspace), not running.

Topics are matched by name relative to the session namespace: ``points`` matches ``points``
and ``/casescan/points``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from casescan_planner.conversions import plan_from_msg
from casescan_planner.core.kinds import SURFACES
from casescan_planner.core.plan import ScanPlan
from casescan_planner.errors import PlannerError

from .core.bag import ensure_readable
from .core.cloud import cloud_fields, cloud_problem
from .core.design import DesignCasing
from .core.report import SessionReport, build_report, casing_of_plan, write_report
from .errors import BagError, ReportError


@dataclass
class SessionData:
    """Everything read from a session bag.

    :ivar points: (N, 3) merged measured points, workpiece frame, m.
    :ivar intensity: (N,) or None.
    :ivar plan: the last ``scan_plan`` decoded, or None (none in the bag, or it does not
        decode here: then ``plan_error`` says why, e.g. a mesh file that is not on this
        machine).
    :ivar status: sim/status messages as dicts (last one last).
    :ivar io_events: io/events messages as dicts.
    :ivar topic_counts: messages per topic in the bag.
    :ivar clouds: PointCloud2 messages; ``malformed_clouds`` of them were skipped.
    :ivar clock_span: last minus first /clock time, s (0 without /clock).
    :ivar bag_duration: receive time span of the bag, s.
    :ivar recovered: the bag was not closed and had to be recovered.
    """

    points: np.ndarray
    intensity: Optional[np.ndarray]
    plan: Optional[ScanPlan]
    status: list[dict[str, Any]] = field(default_factory=list)
    io_events: list[dict[str, Any]] = field(default_factory=list)
    topic_counts: dict[str, int] = field(default_factory=dict)
    clouds: int = 0
    malformed_clouds: int = 0
    malformed_reasons: list[str] = field(default_factory=list)
    clock_span: float = 0.0
    bag_duration: float = 0.0
    recovered: bool = False
    recovery_lost_bytes: int = 0
    plan_error: str = ''


def _topic_is(topic: str, name: str) -> bool:
    return topic == name or topic.endswith('/' + name.lstrip('/'))


def _stamp(t: Any) -> float:
    return float(t.sec) + 1e-9 * float(t.nanosec)


def load_session(bag_dir: Path) -> SessionData:
    """Read a session bag: plan, merged points, status, I/O events, clock, counts.

    A bag left without ``metadata.yaml`` by a killed recorder is recovered first.

    :param bag_dir: rosbag2 directory.
    :raises BagError: when the directory is not a readable bag.
    """
    from rosbags.highlevel import AnyReader

    bag_dir = Path(bag_dir)
    recovery = ensure_readable(bag_dir)
    chunks: list[np.ndarray] = []
    intens: list[np.ndarray] = []
    data = SessionData(points=np.zeros((0, 3)), intensity=None, plan=None)
    clock_first: Optional[float] = None
    clock_last: Optional[float] = None
    try:
        reader = AnyReader([bag_dir])
        reader.open()
    except Exception as exc:
        raise BagError(f'cannot read bag {bag_dir}: {exc}') from exc
    try:
        data.topic_counts = {c.topic: c.msgcount for c in reader.connections}
        data.bag_duration = reader.duration * 1e-9 if reader.message_count else 0.0
        for conn, _stamp_ns, raw in reader.messages():
            topic = conn.topic
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # a message that does not decode is skipped, counted
                if _topic_is(topic, 'points'):
                    data.malformed_clouds += 1
                    data.malformed_reasons.append(f'does not decode: {exc}')
                continue
            if _topic_is(topic, 'points') and conn.msgtype == 'sensor_msgs/msg/PointCloud2':
                data.clouds += 1
                problem = cloud_problem(msg)
                if problem:
                    data.malformed_clouds += 1
                    data.malformed_reasons.append(problem)
                    continue
                f = cloud_fields(msg, ('x', 'y', 'z', 'intensity'))
                if not all(k in f for k in 'xyz'):
                    data.malformed_clouds += 1
                    data.malformed_reasons.append('no x, y, z fields')
                    continue
                chunks.append(np.column_stack([f['x'], f['y'], f['z']]))
                if 'intensity' in f:
                    intens.append(f['intensity'])
            elif _topic_is(topic, 'scan_plan') and conn.msgtype == 'casescan_msgs/msg/ScanPlan':
                try:
                    data.plan, data.plan_error = plan_from_msg(msg), ''
                except PlannerError as exc:
                    data.plan, data.plan_error = None, str(exc)
            elif _topic_is(topic, 'sim/status'):
                data.status.append({
                    'state': int(msg.state), 'pose_index': int(msg.pose_index),
                    'pose_count': int(msg.pose_count), 'sim_time': float(msg.sim_time),
                    'points': int(msg.points), 'tracking_losses': int(msg.tracking_losses),
                    'collisions': int(msg.collisions), 'unreachable': int(msg.unreachable),
                    'progress': float(msg.progress), 'message': str(msg.message)})
            elif _topic_is(topic, 'io/events'):
                data.io_events.append({
                    'sequence': int(msg.sequence), 'from': str(msg.from_name),
                    'to': str(msg.to_name), 'cause': str(msg.cause), 'fault': int(msg.fault),
                    'stamp': _stamp(msg.header.stamp)})
            elif topic == '/clock' or _topic_is(topic, 'clock'):
                t = _stamp(msg.clock)
                clock_first = t if clock_first is None else clock_first
                clock_last = t
    finally:
        reader.close()
    if chunks:
        data.points = np.concatenate(chunks).astype(float)
        if len(intens) == len(chunks):
            data.intensity = np.concatenate(intens).astype(np.float32)
    if clock_first is not None and clock_last is not None:
        data.clock_span = clock_last - clock_first
    if recovery is not None:
        data.recovered = True
        data.recovery_lost_bytes = recovery.lost_bytes
    return data


def report_from_bag(bag_dir: Path, out_dir: Optional[Path] = None, *, spacing: float = 0.001,
                    tolerance: float = 0.001, cell: float = 0.005, ply: bool = True,
                    casing: Optional[DesignCasing] = None,
                    session_runs: Optional[Sequence[dict[str, Any]]] = None,
                    recorder_lost: Optional[dict[str, Any]] = None
                    ) -> tuple[SessionReport, dict[str, Path]]:
    """Read a session bag, compute the report and write it.

    :param bag_dir: rosbag2 directory.
    :param out_dir: where to write (default ``<bag_dir>/../report``).
    :param casing: design casing (default: from the bag's plan).
    :param session_runs: the goal runs of a session whose simulator was restarted (rows of
        :meth:`~casescan_bringup.core.session_runs.RunLog.rows`): summary ``session_runs``
        and a "Session runs" section; None for none.
    :param recorder_lost: what the bag of a recorder that died lost
        (:func:`~casescan_bringup.core.session_runs.recorder_loss`): summary
        ``recorder_lost`` and a line in the report; None for none.
    :returns: the report and the files written.
    :raises BagError: when the bag cannot be read.
    :raises ReportError: when the report cannot be computed (no usable plan and no casing
        given).
    """
    bag_dir = Path(bag_dir)
    t0 = time.perf_counter()
    data = load_session(bag_dir)
    read_s = time.perf_counter() - t0
    if casing is None:
        if data.plan_error:
            raise ReportError(f'the scan_plan of the bag does not decode here: '
                              f'{data.plan_error}')
        casing = casing_of_plan(data.plan)
    extra = {'bag': {'path': str(bag_dir), 'topic_counts': data.topic_counts,
                     'clouds': data.clouds, 'malformed_clouds': data.malformed_clouds,
                     'malformed_reasons': data.malformed_reasons[:20],
                     'recovered': data.recovered,
                     'recovery_lost_bytes': data.recovery_lost_bytes,
                     'duration_s': data.bag_duration, 'clock_span_s': data.clock_span,
                     'read_time_s': read_s}}
    if session_runs:
        extra['session_runs'] = [dict(row) for row in session_runs]
    if recorder_lost is not None:
        extra['recorder_lost'] = dict(recorder_lost)
    report = build_report(data.points, casing, plan=data.plan, status=data.status,
                          io_events=data.io_events, spacing=spacing, tolerance=tolerance,
                          cell=cell, surfaces=SURFACES, extra=extra)
    report.intensity = data.intensity
    files = write_report(report, Path(out_dir) if out_dir else bag_dir.parent / 'report', ply)
    return report, files
