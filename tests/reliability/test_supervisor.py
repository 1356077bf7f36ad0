"""The session runner's process lifetime: killed, hung up, interrupted; nothing left behind.

- SIGKILL of the runner (it cannot stop anything itself): its children get the parent-death
  signal from Linux (repeated as each of its threads ends) and end within seconds; the
  recorder drains and closes its bag; every cloud this
  test saw published before the kill is in the bag; ``casescan-report`` makes a report from
  it; a new session in the same namespace, started right after the kill, runs.
- SIGINT of that new session mid-scan: exit 130, every cloud the simulator published (the
  cancelled goal's frame count) is in the bag (the drain at the stop).
- The runner's terminal closed (a pseudo-terminal hung up: SIGHUP, then every write to it
  fails): it stops like on SIGTERM, exit 130, its output goes on in ``logs/session.log``, the
  bag is closed and holds every cloud published.

Sessions are quick ones (one ring, outer wall, 20,000 points/s, as fast as possible) cut
short a few seconds into the scan.
"""
from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import support.reliability as rh
import support.sessions as ss
from support.reliability import no_stray_processes  # noqa: F401

TABLE = rh.CaseTable('supervisor')
_print_table = rh.table_fixture(TABLE)

NS = '/casescan'
#: The runner's children must be gone this soon after its death ("within a few seconds").
CHILDREN_GONE_S = 10.0
#: "Mid-scan": this many clouds of the session seen by the test before it is stopped.
MID_SCAN_CLOUDS = 20


class CloudWatcher:
    """This test's own subscriber of ``points``: the header stamps it saw, in order."""

    def __init__(self, ros: rh.RosTestNode) -> None:
        """Subscribe (reliable, deep, raw: only the header stamp is read)."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import PointCloud2

        self.stamps: list[tuple[int, int]] = []
        ros.node.create_subscription(PointCloud2, f'{NS}/points', self._on_cloud,
                                     QoSProfile(depth=5000,
                                                reliability=ReliabilityPolicy.RELIABLE),
                                     raw=True)

    def _on_cloud(self, raw: bytes) -> None:
        self.stamps.append(_stamp(raw))


def _stamp(raw: Any) -> tuple[int, int]:
    """Header stamp (sec, nanosec) of a serialized PointCloud2 (CDR: 4-byte encapsulation)."""
    import struct

    return struct.unpack_from('<iI', bytes(raw[4:12]))


def _bag_stamps(bag: Path) -> tuple[list[tuple[int, int]], bool]:
    """Header stamps of the bag's clouds (every message decodes) and whether it was recovered."""
    contents = rh.read_bag(bag)
    return ([(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in contents.of('points')],
            contents.recovered)


def _spin_until(ros: rh.RosTestNode, predicate: Any, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, f'timed out after {timeout} s: {what}'
        ros.spin_once(0.05)


def _drain_checked(out: Path, label: str) -> tuple[int, int]:
    """The session's drain: (clouds the simulator published, clouds in the bag); 0 lost."""
    session = json.loads((out / 'session.json').read_text())
    expected = session['drain']['expected']
    stamps, recovered = _bag_stamps(out / 'bag')
    assert not recovered, f'{label}: the bag was not closed'
    assert expected is not None and expected > 0, session
    assert len(stamps) == expected, (f'{label}: {len(stamps)} clouds in the bag, the '
                                     f'simulator published {expected}')
    return expected, len(stamps)


def test_killed_runner_takes_its_children_and_a_new_session_starts(ros_node: rh.RosTestNode,
                                                                   tmp_path: Path) -> None:
    """SIGKILL the runner: children gone within seconds, bag readable, next session runs."""
    config = ss.session_config(tmp_path)
    watcher = CloudWatcher(ros_node)
    first = ss.SessionRun(config, tmp_path / 'first', args=(*ss.QUICK, '--no-report'))
    try:
        first.wait_for('scan started', 240.0)
        _spin_until(ros_node, lambda: len(watcher.stamps) >= 50, 120.0, 'clouds published')
        pids = first.pids()
        first.signal(signal.SIGKILL)
        killed = time.monotonic()
        seen = list(watcher.stamps)  # published before the kill
        second = ss.SessionRun(config, tmp_path / 'second', args=(*ss.QUICK, '--no-report'))
        try:
            left = rh.wait_gone(list(pids.values()), CHILDREN_GONE_S)
            gone_after = time.monotonic() - killed
            assert not left, {k: p for k, p in pids.items() if p in left}
            rec_log = (first.out / 'logs' / 'recorder.log').read_text(errors='replace')
            # the new session, started at once in the same namespace, gets to its scan
            second.wait_for('scan started', 240.0)
            # mid-scan: the simulator (it builds its world from the plan first) measures
            n0 = len(watcher.stamps)
            _spin_until(ros_node, lambda: len(watcher.stamps) >= n0 + MID_SCAN_CLOUDS, 120.0,
                        'clouds of the new session')
            second.signal(signal.SIGINT)
            second_code = second.finish(120.0)
        finally:
            if second.poll() is None:
                second.kill()
    finally:
        if first.poll() is None:
            first.kill()
    assert second_code == 130, second.output()[-4000:]
    assert 'interrupted by SIGINT' in second.output()
    published, in_bag = _drain_checked(second.out, 'interrupted session')
    # the killed session's bag: closed by the recorder (SIGTERM at its parent's death),
    # or recovered; every cloud published before the kill is in it
    stamps, recovered = _bag_stamps(first.out / 'bag')
    missing = set(seen) - set(stamps)
    report = subprocess.run([str(rh.executable_path('casescan_bringup', 'casescan-report')),
                             str(first.out / 'bag'), '--out', str(tmp_path / 'report')],
                            env=rh.ros_environment(), capture_output=True, text=True,
                            timeout=300)
    TABLE.add('SIGKILL of the runner mid-scan',
              f'children {sorted(pids)} gone {gone_after:.1f} s after the kill; bag '
              f'{"recovered" if recovered else "closed by the recorder"}, '
              f'{len(stamps)} clouds; casescan-report exit {report.returncode}',
              f'{len(missing)} of the {len(seen)} clouds seen before the kill')
    TABLE.add('new session at once in the same namespace, then SIGINT mid-scan',
              f'scan started; exit {second_code}; bag closed',
              f'{published - in_bag} of {published} clouds published')
    assert 'casescan_recorder: closed' in rec_log, rec_log[-3000:]  # on its SIGTERM
    assert not missing, f'{len(missing)} clouds published before the kill are not in the bag'
    assert report.returncode == 0, report.stdout[-2000:] + report.stderr[-2000:]
    assert (tmp_path / 'report' / 'report.md').exists()


def test_hang_up_stops_the_session_like_sigterm(ros_node: rh.RosTestNode,
                                                tmp_path: Path) -> None:
    """The terminal closes mid-scan: the runner stops cleanly, exit 130, nothing lost."""
    config = ss.session_config(tmp_path)
    out = tmp_path / 'session'
    watcher = CloudWatcher(ros_node)
    run = ss.SessionRun(config, out, args=(*ss.QUICK, '--no-report'), terminal=True)
    try:
        run.wait_for('scan started', 240.0)
        _spin_until(ros_node, lambda: len(watcher.stamps) >= MID_SCAN_CLOUDS, 120.0,
                    'clouds published')
        pids = run.pids()
        run.hang_up()
        code = run.finish(120.0)
    finally:
        if run.poll() is None:
            run.kill()
    log = (out / 'logs' / 'session.log').read_text(errors='replace')
    left = rh.wait_gone(list(pids.values()), 5.0)
    published, in_bag = _drain_checked(out, 'hung-up session')
    TABLE.add('terminal closed (pty hang-up) mid-scan',
              f'exit {code}, children stopped, output went on in logs/session.log, bag closed',
              f'{published - in_bag} of {published} clouds published')
    assert code == 130, log[-4000:]
    assert 'interrupted by SIGHUP' in log, log[-4000:]
    assert 'Traceback' not in log, log[-4000:]
    assert not left, left
