"""Kill and resume: SIGKILL of the simulator or of the recorder in the middle of a session.

The session runner (``casescan_bringup session``) runs a one-ring casing (quick: about 120
poses), outer wall, as fast as possible. The test watches the session topics itself (its own
subscriber on ``points`` and ``sim/status``) and kills a process through ``pids.json``:

- simulator killed: the runner restarts it and resumes the goal from the last completed pose
  (``start_index``); ``session.json`` and the report show both runs and the gap; every cloud
  the test saw before the kill is in the bag;
- recorder killed: the runner stops the scan, recovers the bag and says what was lost; the bag
  reads back and holds a prefix of the cloud stream (everything up to its last flushed chunk).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

import support.reliability as rh
import support.sessions as ss
from support.reliability import no_stray_processes  # noqa: F401

TABLE = rh.CaseTable('kill and resume')
_print_table = rh.table_fixture(TABLE)

NS = '/casescan'
KILL_AT_POSE = 30


def _start(tmp: Path, *extra: str) -> subprocess.Popen:
    argv = [str(rh.executable_path('casescan_bringup', 'session')), '--config',
            str(ss.session_config(tmp)), '--out', str(tmp / 'session'), '--surfaces', 'outer',
            '--point-rate', '20000', '--time-scale', '0', *extra]
    return subprocess.Popen(argv, env=rh.ros_environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


class Watcher:
    """The test's own view of the session: clouds (header stamps) and sim/status."""

    def __init__(self, ros: rh.RosTestNode) -> None:
        """Subscribe ``points`` (reliable, deep) and ``sim/status``."""
        from casescan_msgs.msg import ScanProgress
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import PointCloud2

        self.clouds: list[tuple[int, int]] = []
        self.pose = -1
        qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        ros.node.create_subscription(PointCloud2, f'{NS}/points', self._on_cloud, qos,
                                     raw=False)
        ros.node.create_subscription(ScanProgress, f'{NS}/sim/status', self._on_status, 10)

    def _on_cloud(self, msg: Any) -> None:
        self.clouds.append((msg.header.stamp.sec, msg.header.stamp.nanosec))

    def _on_status(self, msg: Any) -> None:
        if msg.state == msg.STATE_RUNNING:
            self.pose = max(self.pose, int(msg.pose_index))


def _kill_when_busy(ros: rh.RosTestNode, proc: subprocess.Popen, out: Path, label: str,
                    watcher: Watcher) -> tuple[int, int]:
    """Wait until the scan passed pose :data:`KILL_AT_POSE`; SIGKILL ``label``'s process.

    :returns: (killed pid, clouds the test had seen at the kill).
    """
    end = time.monotonic() + 240.0
    while watcher.pose < KILL_AT_POSE or not watcher.clouds:
        assert proc.poll() is None, f'session ended before the kill:\n{proc.stderr.read()}'
        assert time.monotonic() < end, 'the scan did not get going'
        ros.spin_once(0.05)
    pid = json.loads((out / 'pids.json').read_text())[label]
    os.kill(pid, signal.SIGKILL)
    seen = len(watcher.clouds)
    return pid, seen


def _finish(ros: rh.RosTestNode, proc: subprocess.Popen,
            timeout: float) -> tuple[int, str, str]:
    """Spin (the watcher keeps receiving) until the runner exits; bounded."""
    end = time.monotonic() + timeout
    while proc.poll() is None:
        if time.monotonic() > end:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
            pytest.fail(f'session did not finish in {timeout} s:\n{err[-4000:]}')
        ros.spin_once(0.05)
    out, err = proc.communicate()
    return proc.returncode, out, err


def _bag_cloud_stamps(bag: Path) -> list[tuple[int, int]]:
    """Header stamps of the bag's clouds; every message of the bag decodes (clouds too)."""
    stamps = []
    for _, msg in rh.read_bag(bag).of('points'):
        assert len(msg.data) == msg.width * msg.height * msg.point_step, msg.header
        stamps.append((msg.header.stamp.sec, msg.header.stamp.nanosec))
    return stamps


def test_simulator_killed_mid_session_is_restarted_and_resumed(ros_node: rh.RosTestNode,
                                                               tmp_path: Path) -> None:
    """SIGKILL the simulator: restart, resume from the last completed pose, nothing lost."""
    watcher = Watcher(ros_node)
    proc = _start(tmp_path)
    out = tmp_path / 'session'
    pid, seen = _kill_when_busy(ros_node, proc, out, 'sim', watcher)
    before_kill = set(watcher.clouds[:seen])
    code, stdout, err = _finish(ros_node, proc, 300.0)
    assert code == 0, err[-4000:]
    assert 'resuming from pose' in err and 'scan resumed from pose' in err, err[-3000:]
    session = json.loads((out / 'session.json').read_text())
    runs = session['runs']
    assert len(runs) == 2, runs
    first, second = runs
    assert first['outcome'].startswith('simulator died (exit code -9)')
    assert second['start_index'] == first['last_completed'] >= 1
    assert second['start_index'] <= first['pose_index']
    assert second['outcome'].startswith('completed'), second
    assert second['gap_s'] > 0
    # the report shows the gap and the resumed part
    summary = json.loads((out / 'report' / 'summary.json').read_text())
    assert [r['start_index'] for r in summary['session_runs']] == [0, second['start_index']]
    assert '## Session runs' in (out / 'report' / 'report.md').read_text()
    assert 'run 2: from pose' in stdout
    # the bag holds everything published before the kill (and after the restart)
    in_bag = _bag_cloud_stamps(out / 'bag')
    missing = before_kill - set(in_bag)
    rec = json.loads((out / 'bag' / 'recorder_summary.json').read_text())
    assert not missing, f'{len(missing)} clouds published before the kill are not in the bag'
    assert sum(rec['dropped'].values()) == 0
    assert set(watcher.clouds) <= set(in_bag)
    TABLE.add(f'simulator SIGKILLed at pose {first["pose_index"]} (pid {pid})',
              f"restarted, resumed from pose {second['start_index']} after a gap of "
              f"{second['gap_s']:.1f} s, poses {second['start_index']}..{first['pose_index']} "
              f"run again; scan completed ({len(in_bag)} clouds in the bag)",
              f'none: all {len(before_kill)} clouds seen before the kill are in the bag; the '
              f'interrupted segment is measured again')


def test_recorder_killed_mid_session_leaves_a_readable_bag(ros_node: rh.RosTestNode,
                                                           tmp_path: Path) -> None:
    """SIGKILL the recorder: the runner stops, recovers the bag and says what was lost."""
    watcher = Watcher(ros_node)
    proc = _start(tmp_path, '--no-report')
    out = tmp_path / 'session'
    pid, seen = _kill_when_busy(ros_node, proc, out, 'recorder', watcher)
    code, stdout, err = _finish(ros_node, proc, 120.0)
    assert code == 1, err[-4000:]
    assert 'recorder lost' in err and 'recovered up to its last flushed chunk' in err, err
    assert 'recorder lost' in stdout
    session = json.loads((out / 'session.json').read_text())
    lost = session['recorder_lost']
    assert lost['exit_code'] == -signal.SIGKILL and lost['recovered']
    # readable: metadata written by the recovery, every message decodes
    assert (out / 'bag' / 'metadata.yaml').exists()
    in_bag = _bag_cloud_stamps(out / 'bag')
    assert len(in_bag) == lost['clouds_in_bag'] > 0
    # up to the last flushed chunk: the bag's clouds are the first clouds of the stream
    last = max(in_bag)
    holes = [c for c in watcher.clouds if c <= last and c not in set(in_bag)]
    assert not holes, (f'the bag is not a prefix of the stream: {len(holes)} clouds before its '
                       f'last one missing (first {holes[:3]}), bag {len(in_bag)} clouds, '
                       f'stream {len(watcher.clouds)}, sorted bag {in_bag == sorted(in_bag)}, '
                       f'sorted stream {watcher.clouds == sorted(watcher.clouds)}')
    lost_clouds = len(watcher.clouds) - len(in_bag)
    TABLE.add(f'recorder SIGKILLed mid-session (pid {pid})',
              f'runner stopped the scan (exit 1), recovered the bag: {lost["messages_in_bag"]} '
              f'messages, {len(in_bag)} clouds readable, a prefix of the stream',
              f'{lost_clouds} of {len(watcher.clouds)} clouds the test saw (after the last '
              f'flushed chunk, {lost["truncated_bytes"]} bytes cut off)')
