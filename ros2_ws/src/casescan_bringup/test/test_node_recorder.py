"""Integration tests of the recorder executable: counts, decoding, SIGTERM and SIGKILL."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from helpers import SMALL, cloud_msg, plan_msg  # noqa: E402

NS = '/rec_test'
TOPICS = {  # topic -> message count to publish
    'points': 20, 'sim/status': 25, 'io/events': 15, 'io/scanner/trigger': 8, 'scan_plan': 1,
}


def read_bag(bag):
    from rosbags.highlevel import AnyReader

    decoded = {}
    with AnyReader([Path(bag)]) as reader:
        for conn, _, raw in reader.messages():
            decoded.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return decoded


def publish_session(ros_node, recorder_status):
    """Publish TOPICS' counts of messages (one PointCloud2 malformed); return counts sent."""
    from casescan_msgs.msg import IoEvent, ScanProgress
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Bool, String

    from casescan_msgs.msg import ScanPlan

    node = ros_node.node
    latched = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pubs = {
        'points': node.create_publisher(PointCloud2, f'{NS}/points', 100),
        'sim/status': node.create_publisher(ScanProgress, f'{NS}/sim/status', 100),
        'io/events': node.create_publisher(IoEvent, f'{NS}/io/events', QoSProfile(
            depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)),
        'io/scanner/trigger': node.create_publisher(Bool, f'{NS}/io/scanner/trigger', latched),
        'scan_plan': node.create_publisher(ScanPlan, f'{NS}/scan_plan', latched),
    }
    node.create_subscription(String, f'{NS}/recorder/status',
                             lambda m: recorder_status.append(json.loads(m.data)), 10)
    assert ros_node.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()),
                               15), 'recorder did not subscribe'
    rng = np.random.default_rng(3)
    pubs['scan_plan'].publish(plan_msg(SMALL))
    for i in range(max(TOPICS.values())):
        if i < TOPICS['points']:
            msg = cloud_msg(rng.random((5000, 3)), stamp_ns=i)
            if i == 7:
                msg.width = 6000  # declared size does not match the data
            pubs['points'].publish(msg)
        if i < TOPICS['sim/status']:
            pubs['sim/status'].publish(ScanProgress(pose_index=i, sim_time=0.1 * i))
        if i < TOPICS['io/events']:
            pubs['io/events'].publish(IoEvent(sequence=i + 1, cause='test'))
        if i < TOPICS['io/scanner/trigger']:
            pubs['io/scanner/trigger'].publish(Bool(data=bool(i % 2)))
        ros_node.spin_for(0.01)
    return dict(TOPICS)


def received_all(status, sent):
    if not status:
        return False
    got = status[-1]['received']
    return all(got.get(f'{NS}/{t}', 0) >= n for t, n in sent.items())


def test_recorder_records_everything_and_closes_on_sigterm(launch_node, ros_node, tmp_path):
    bag = tmp_path / 'bag'
    proc = launch_node('casescan_bringup', 'recorder', namespace=NS,
                       params={'bag_path': str(bag), 'flush_period': 0.1,
                               'status_period': 0.2})
    proc.wait_for_node(f'{NS}/casescan_recorder', 20)
    status: list = []
    sent = publish_session(ros_node, status)
    assert ros_node.spin_until(lambda: received_all(status, sent), 15), status[-1:]
    # the status tells who publishes to each recorded topic (this test node, once)
    assert status[-1]['publishers'][f'{NS}/points'] == 1
    assert proc.stop(signal.SIGTERM, 15) == 0, proc.output()
    assert 'Traceback' not in proc.output()
    decoded = read_bag(bag)
    assert {t: len(decoded.get(f'{NS}/{t}', [])) for t in sent} == sent
    assert [m.sequence for m in decoded[f'{NS}/io/events']] == list(range(1, 16))
    assert decoded[f'{NS}/scan_plan'][0].casing.bottom_radius == SMALL['bottom_radius']
    assert len(decoded[f'{NS}/scan_plan'][0].poses) == 24
    assert decoded[f'{NS}/points'][7].width == 6000  # stored as received
    summary = json.loads((bag / 'recorder_summary.json').read_text())
    assert summary['malformed_clouds'] == {f'{NS}/points': 1}
    assert sum(summary['dropped'].values()) == 0
    assert (bag / 'metadata.yaml').exists()


def test_sigkill_leaves_a_bag_readable_up_to_the_last_flush(ros_node, tmp_path):
    from casescan_common.testing import NodeProcess, executable_path, ros_environment

    from casescan_bringup.session_bag import load_session

    bag = tmp_path / 'bag'
    argv = [str(executable_path('casescan_bringup', 'recorder')), '--ros-args', '-r',
            f'__ns:={NS}', '-p', f'bag_path:={bag}', '-p', 'flush_period:=0.1',
            '-p', 'status_period:=0.2']
    proc = NodeProcess(argv, ros_environment())
    try:
        proc.wait_for_node(f'{NS}/casescan_recorder', 20)
        status: list = []
        sent = publish_session(ros_node, status)
        assert ros_node.spin_until(lambda: received_all(status, sent), 15)
        written = sum(sent.values())
        assert ros_node.spin_until(
            lambda: sum(status[-1]['written'].values()) >= written, 10)
        ros_node.spin_for(0.5)  # several flush periods after the last write
        proc.proc.send_signal(signal.SIGKILL)
        proc.proc.wait(10)
    finally:
        if proc.running():
            proc.proc.kill()
            proc.proc.wait(5)
    assert not (bag / 'metadata.yaml').exists()
    data = load_session(bag)  # recovers the bag
    assert data.recovered
    counts = {t: data.topic_counts.get(f'{NS}/{t}', 0) for t in sent}
    assert counts == sent
    assert data.clouds == 20 and data.malformed_clouds == 1
    assert (bag / 'metadata.yaml').exists()


def test_bad_configuration_exits_non_zero_with_a_message(tmp_path):
    from casescan_common.testing import executable_path, ros_environment

    argv = [str(executable_path('casescan_bringup', 'recorder')), '--ros-args', '-p',
            f'bag_path:={tmp_path / "b"}', '-p', 'topics:=[a, b]', '-p',
            'types:=[std_msgs/msg/Bool]']
    start = time.monotonic()
    out = subprocess.run(argv, env=ros_environment(), capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 1
    assert 'same length' in out.stderr
    assert time.monotonic() - start < 30
    argv[-1] = 'types:=[nope_msgs/msg/X, std_msgs/msg/Bool]'
    out = subprocess.run(argv, env=ros_environment(), capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 1 and 'nope_msgs/msg/X' in out.stderr


def test_full_disk_closes_the_bag_and_exits_3(ros_node, tmp_path):
    """On a 16 MiB tmpfs: the recorder closes a readable bag before the disk is full, exit 3."""
    from casescan_common.testing import NodeProcess, executable_path, ros_environment
    from casescan_common.testing import free_bytes, small_tmpfs
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    min_free = 4 * 2**20
    with small_tmpfs(tmp_path / 'disk', 16) as disk:
        bag = disk / 'bag'
        argv = [str(executable_path('casescan_bringup', 'recorder')), '--ros-args', '-r',
                f'__ns:={NS}', '-p', f'bag_path:={bag}', '-p', 'flush_period:=0.1',
                '-p', 'status_period:=0.2', '-p', f'min_free_bytes:={min_free}']
        proc = NodeProcess(argv, ros_environment())
        try:
            proc.wait_for_node(f'{NS}/casescan_recorder', 20)
            status: list = []
            ros_node.node.create_subscription(
                String, f'{NS}/recorder/status', lambda m: status.append(json.loads(m.data)),
                10)
            pub = ros_node.node.create_publisher(PointCloud2, f'{NS}/points', 100)
            assert ros_node.spin_until(lambda: pub.get_subscription_count() > 0, 15)
            rng = np.random.default_rng(5)
            sent = 0
            end = time.monotonic() + 120
            while proc.running():  # 20,000 points = 400 kB a cloud: 16 MiB in ~40 clouds
                assert time.monotonic() < end, 'the recorder did not stop on the full disk'
                assert sent < 400, 'the recorder goes on writing past the disk size'
                pub.publish(cloud_msg(rng.random((20000, 3)), stamp_ns=sent))
                sent += 1
                ros_node.spin_for(0.02)
            code = proc.proc.wait(10)
        finally:
            if proc.running():
                proc.stop(signal.SIGKILL, 5)
        out = proc.output()
        free_after = free_bytes(disk)
        assert code == 3, out
        assert 'disk full' in out and 'Traceback' not in out and 'No space left' not in out, out
        assert free_after >= min_free, (free_after, min_free)  # the close fitted
        summary = json.loads((bag / 'recorder_summary.json').read_text())
        assert summary['disk_full']['min_free_bytes'] == min_free
        decoded = read_bag(bag)  # every message decodes; metadata.yaml written
        clouds = decoded.get(f'{NS}/points', [])
        assert len(clouds) == summary['written'][f'{NS}/points'] > 10
        assert [c.header.stamp.nanosec for c in clouds] == list(range(len(clouds)))
        assert summary['received'][f'{NS}/points'] == \
            len(clouds) + summary['unwritten'][f'{NS}/points']
