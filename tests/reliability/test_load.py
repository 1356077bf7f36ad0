"""Load: the simulator at the scanner's full rate (480,000 points/s), recorded and echoed.

The simulator runs a hand-made plan in real time (``time_scale`` 1, so the rate is the real
480,000 points/s) with the trigger from the plan; the recorder records the session topics and a
second subscriber (this test's node, deserializing every cloud as ``ros2 topic echo`` does)
counts the clouds. Nothing may be lost: the simulator's result, the recorder's counts, the bag
and the echo subscriber agree. Memory is sampled (RSS of the simulator and the recorder) and
must stay bounded: below a ceiling, and in the soak not growing between its first and last
thirds.

The short version (always run) covers a few seconds of simulated time; ``CASESCAN_SOAK=1``
runs the soak (``CASESCAN_SOAK_SEGMENTS`` scan segments of 3 s each, default 60: about four
minutes of simulated time).
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import pytest

import support.reliability as rh
from support.reliability import no_stray_processes  # noqa: F401

TABLE = rh.CaseTable('load')
_print_table = rh.table_fixture(TABLE)

FULL_RATE = 480000.0
RSS_CEILING_MB = 1500.0
SOAK = os.environ.get('CASESCAN_SOAK') == '1'


def _rss_mb(pid: int) -> float:
    """Resident set size of ``pid``, MiB (0 when it is gone)."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _run_load(ros: rh.RosTestNode, tmp: Path, ns: str, segments: int) -> dict[str, Any]:
    """Run the plan at full rate with recorder and echo subscriber; return the figures."""
    from casescan_msgs.action import ExecuteScan
    from rclpy.action import ActionClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    bag = tmp / 'bag'
    nodes = rh.NodeSet()
    with nodes:
        rec = nodes.start('recorder', 'recorder', namespace=ns,
                          params={'bag_path': str(bag), 'status_period': 0.2})
        sim = nodes.start('sim', 'sim', namespace=ns,
                          params={'trigger_source': 'plan', 'time_scale': 1.0,
                                  'point_rate': FULL_RATE, 'noise': False})
        rh.wait_nodes(ros, [rh.node_fqn('recorder', ns), rh.node_fqn('sim', ns)],
                      [rec, sim], 60.0)
        echo = {'clouds': 0, 'points': 0}

        def on_cloud(msg: Any) -> None:
            echo['clouds'] += 1
            echo['points'] += msg.width * msg.height

        echo_sub = ros.node.create_subscription(
            PointCloud2, f'{ns}/points', on_cloud,
            QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE))
        status: dict = {}
        ros.node.create_subscription(String, f'{ns}/recorder/status',
                                     lambda m: status.update(json.loads(m.data)), 10)
        # a volatile subscription gets only what is published after it matched the publisher:
        # both subscribers must have discovered the simulator's publisher before the scan
        rh.wait_for(ros, lambda: echo_sub.get_publisher_count() >= 1 and
                    status.get('publishers', {}).get(f'{ns}/points', 0) >= 1, 30.0,
                    'echo subscriber and recorder matched to the points publisher')
        client = ActionClient(ros.node, ExecuteScan, f'{ns}/execute_scan')
        rh.wait_for(ros, client.server_is_ready, 15.0, 'execute_scan server')
        plan = rh.make_plan(segments=segments, length=0.12, z0=0.25,
                            pitch=min(0.03, 0.3 / segments))
        handle = ros.wait_future(client.send_goal_async(ExecuteScan.Goal(plan=plan)), 10.0)
        assert handle.accepted
        result = handle.get_result_async()
        rss: list[tuple[float, float, float]] = []
        started = time.monotonic()
        last_sample = 0.0
        budget = 120.0 + 10.0 * segments
        while not result.done():
            assert time.monotonic() - started < budget, 'the load run did not finish'
            ros.spin_once(0.01)
            if time.monotonic() - last_sample >= 0.5:
                last_sample = time.monotonic()
                rss.append((last_sample - started, _rss_mb(sim.proc.pid),
                            _rss_mb(rec.proc.pid)))
        res = result.result().result
        wall = time.monotonic() - started
        topic = f'{ns}/points'
        rh.wait_for(ros, lambda: echo['clouds'] >= res.frames and
                    status.get('received', {}).get(topic, -1) >= res.frames and
                    status.get('queue_depth', 1) == 0, 60.0,
                    f'echo and recorder receive all {res.frames} clouds')
        codes = nodes.stop_all()
    assert codes == {'recorder': 0, 'sim': 0}, codes
    summary = json.loads((bag / 'recorder_summary.json').read_text())
    contents = rh.read_bag(bag, skip_types=['sensor_msgs/msg/PointCloud2'])
    return {'result': res, 'wall': wall, 'echo': echo, 'summary': summary, 'topic': topic,
            'bag_clouds': len(contents.of('points')), 'rss': rss}


def _check(fig: dict[str, Any], label: str) -> None:
    """No loss (counts compared) and bounded memory; one table row."""
    res, echo, summary, topic = fig['result'], fig['echo'], fig['summary'], fig['topic']
    rss = fig['rss']
    peak_sim = max((r[1] for r in rss), default=0.0)
    peak_rec = max((r[2] for r in rss), default=0.0)
    rate = res.points / res.simulated_duration if res.simulated_duration else 0.0
    lost = {'echo': res.frames - echo['clouds'],
            'recorder': res.frames - summary['received'][topic],
            'bag': res.frames - fig['bag_clouds'],
            'dropped': sum(summary['dropped'].values())}
    TABLE.add(label, f'{res.points} points in {res.frames} clouds, {res.simulated_duration:.1f} '
              f's simulated in {fig["wall"]:.1f} s wall ({rate:.0f} points/s simulated); peak '
              f'RSS sim {peak_sim:.0f} MiB, recorder {peak_rec:.0f} MiB',
              ', '.join(f'{k} {v}' for k, v in lost.items()))
    assert res.success, res.message
    assert res.points > 0 and res.frames > 0
    assert echo['points'] == res.points
    assert all(v == 0 for v in lost.values()), lost
    assert summary['written'][topic] == res.frames
    assert peak_sim < RSS_CEILING_MB and peak_rec < RSS_CEILING_MB, (peak_sim, peak_rec)
    if len(rss) >= 30:  # long enough to compare the first and the last third
        third = len(rss) // 3
        for col, name in ((1, 'sim'), (2, 'recorder')):
            early = max(r[col] for r in rss[third:2 * third])
            late = max(r[col] for r in rss[2 * third:])
            assert late <= early * 1.25 + 50.0, f'{name} RSS grows: {early:.0f} -> {late:.0f}'


def test_full_rate_short(ros_node: rh.RosTestNode, tmp_path: Path) -> None:
    """A few seconds at 480,000 points/s: nothing lost, memory bounded."""
    fig = _run_load(ros_node, tmp_path, '/rel_load', segments=2)
    _check(fig, 'full rate, short (2 segments)')


@pytest.mark.soak
@pytest.mark.skipif(not SOAK, reason='long soak: set CASESCAN_SOAK=1')
def test_full_rate_soak(ros_node: rh.RosTestNode, tmp_path: Path) -> None:
    """Minutes of simulated time at 480,000 points/s: nothing lost, memory not growing."""
    segments = int(os.environ.get('CASESCAN_SOAK_SEGMENTS', '60'))
    fig = _run_load(ros_node, tmp_path, '/rel_soak', segments=segments)
    _check(fig, f'full rate, soak ({segments} segments)')
