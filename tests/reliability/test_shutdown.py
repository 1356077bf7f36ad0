"""Shutdown: SIGINT and SIGTERM to every node, idle and busy, end it cleanly.

Clean means exit code 0 and no ``Traceback`` in the output; the recorder's bag is closed
(``metadata.yaml`` written) and holds every message published to it before the signal (it
drains what is in flight first). "Busy" is confirmed, not assumed: the recorder has written
clouds and a burst is still being delivered; the planner has spent CPU time on the request
and not answered yet. The autouse fixture of :mod:`support.reliability` fails any test that
leaves a node process of this run behind.
"""
from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

import support.reliability as rh
from support.reliability import no_stray_processes  # noqa: F401

TABLE = rh.CaseTable('shutdown')
_print_table = rh.table_fixture(TABLE)

SIGNALS = [signal.SIGINT, signal.SIGTERM]


def _clean(proc: rh.NodeProcess, code: int) -> str:
    """Describe the exit for the table; '' when clean."""
    problems = []
    if code != 0:
        problems.append(f'exit code {code}')
    if 'Traceback' in proc.output():
        problems.append('Traceback in the output')
    return ', '.join(problems)


@pytest.mark.parametrize('sig', SIGNALS, ids=lambda s: s.name)
def test_idle_nodes_stop_cleanly(ros_node: rh.RosTestNode, tmp_path: Path,
                                 sig: signal.Signals) -> None:
    """Every node, idle, stops on the signal with exit code 0 and no traceback."""
    ns = f'/rel_down_idle_{sig.name.lower()}'
    nodes = rh.NodeSet()
    with nodes:
        nodes.start('planner', 'planner', namespace=ns)
        nodes.start('io', 'io', namespace=ns)
        nodes.start('sim', 'sim', namespace=ns)
        nodes.start('recorder', 'recorder', namespace=ns,
                    params={'bag_path': str(tmp_path / 'bag')})
        rh.wait_nodes(ros_node, [rh.node_fqn(k, ns) for k in rh.NODES],
                      list(nodes.procs.values()), 60.0)
        codes = nodes.stop_all(sig, 20.0)
    failures = {}
    for key, proc in nodes.procs.items():
        problem = _clean(proc, codes[key])
        TABLE.add(f'{sig.name} to idle {key}', problem or 'exit 0, no traceback')
        if problem:
            failures[key] = problem + '\n' + proc.output()[-2000:]
    assert (tmp_path / 'bag' / 'metadata.yaml').exists()
    assert not failures, failures


@pytest.mark.parametrize('sig', SIGNALS, ids=lambda s: s.name)
def test_sim_mid_goal_stops_cleanly(ros_node: rh.RosTestNode, sig: signal.Signals) -> None:
    """The simulator, running a goal in real time, stops cleanly on the signal."""
    from casescan_msgs.action import ExecuteScan
    from rclpy.action import ActionClient

    ns = f'/rel_down_sim_{sig.name.lower()}'
    nodes = rh.NodeSet()
    with nodes:
        sim = nodes.start('sim', 'sim', namespace=ns,
                          params={'trigger_source': 'plan', 'time_scale': 1.0})
        rh.wait_nodes(ros_node, [rh.node_fqn('sim', ns)], [sim], 30.0)
        client = ActionClient(ros_node.node, ExecuteScan, f'{ns}/execute_scan')
        rh.wait_for(ros_node, client.server_is_ready, 15.0, 'execute_scan server')
        feedback: list = []
        handle = ros_node.wait_future(client.send_goal_async(
            ExecuteScan.Goal(plan=rh.make_plan(segments=3)),
            feedback_callback=feedback.append), 10.0)
        assert handle.accepted
        rh.wait_for(ros_node, lambda: len(feedback) >= 3, 20.0, 'goal feedback')
        code = sim.stop(sig, 20.0)
    problem = _clean(sim, code)
    TABLE.add(f'{sig.name} to sim mid-goal', problem or 'exit 0, no traceback')
    assert not problem, sim.output()[-3000:]


def _cloud(n: int) -> object:
    from sensor_msgs.msg import PointCloud2, PointField

    msg = PointCloud2(height=1, width=n, point_step=12, row_step=12 * n, is_dense=True)
    msg.fields = [PointField(name=c, offset=4 * i, datatype=7, count=1)
                  for i, c in enumerate('xyz')]
    msg.data = np.random.default_rng(0).random(3 * n, dtype=np.float32).tobytes()
    return msg


@pytest.mark.parametrize('sig', SIGNALS, ids=lambda s: s.name)
def test_recorder_mid_write_stops_cleanly(ros_node: rh.RosTestNode, tmp_path: Path,
                                          sig: signal.Signals) -> None:
    """The recorder, writing a stream of clouds, closes the bag and exits 0 on the signal."""
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    ns = f'/rel_down_rec_{sig.name.lower()}'
    bag = tmp_path / 'bag'
    nodes = rh.NodeSet()
    with nodes:
        rec = nodes.start('recorder', 'recorder', namespace=ns,
                          params={'bag_path': str(bag), 'status_period': 0.1})
        rh.wait_nodes(ros_node, [rh.node_fqn('recorder', ns)], [rec], 30.0)
        status: list = []
        ros_node.node.create_subscription(String, f'{ns}/recorder/status',
                                          lambda m: status.append(json.loads(m.data)), 10)
        # a history deep enough that the publisher never overwrites a cloud the recorder has
        # not acknowledged (at most 40 + 30 in flight, see below)
        pub = ros_node.node.create_publisher(PointCloud2, f'{ns}/points', 200)
        rh.wait_for(ros_node, lambda: pub.get_subscription_count() > 0, 15.0,
                    'recorder subscribes')
        cloud = _cloud(20000)
        topic = f'{ns}/points'
        sent = 0
        end = time.monotonic() + 60.0
        while not (status and status[-1]['written'].get(topic, 0) >= 20):
            assert time.monotonic() < end, 'the recorder does not write'
            received = status[-1]['received'].get(topic, 0) if status else 0
            if sent - received < 40:
                pub.publish(cloud)
                sent += 1
            ros_node.spin_once(0.005)
        for _ in range(30):  # a burst still in flight when the signal arrives
            pub.publish(cloud)
            sent += 1
        code = rec.stop(sig, 30.0)
    problem = _clean(rec, code)
    closed = (bag / 'metadata.yaml').exists()
    contents = rh.read_bag(bag, skip_types=['sensor_msgs/msg/PointCloud2']) if closed else None
    in_bag = len(contents.of('points')) if contents else 0
    summary = json.loads((bag / 'recorder_summary.json').read_text()) if closed else {}
    written = summary.get('written', {}).get(topic, -1)
    TABLE.add(f'{sig.name} to recorder mid-write (a burst of 30 clouds in flight)',
              (problem or 'exit 0, no traceback') + f'; bag closed={closed}, '
              f'{in_bag} clouds in the bag = {written} written',
              f'{sent - in_bag} of {sent} published')
    assert not problem, rec.output()[-3000:]
    assert closed and not contents.recovered
    assert in_bag == written > 0
    assert in_bag == sent, (f'{sent - in_bag} of {sent} clouds published before the signal lost'
                            + rec.output()[-2000:])


def _cpu_s(pid: int) -> float:
    """CPU time (user + system) of a process so far, s."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def test_planner_mid_request_stops_cleanly(ros_node: rh.RosTestNode, tmp_path: Path) -> None:
    """The planner, computing a plan_scan answer, stops cleanly on SIGTERM and SIGINT.

    The request plans for a finely meshed casing (~240,000 triangles: seconds of work). The
    signal is sent once the planner has spent 0.5 s of CPU time since the request and has not
    answered yet, so the request is being computed when the signal arrives.
    """
    from casescan_msgs.srv import PlanScan
    from casescan_planner.core.casing import casing_from_parameters

    mesh = casing_from_parameters(0.425, 0.6, 0.12435499454676144, 0.004,
                                  with_features=False).mesh(0.004)
    path = tmp_path / 'casing.stl'
    mesh.export(path)
    for sig in SIGNALS:
        ns = f'/rel_down_plan_{sig.name.lower()}'
        nodes = rh.NodeSet()
        with nodes:
            planner = nodes.start('planner', 'planner', namespace=ns)
            rh.wait_nodes(ros_node, [rh.node_fqn('planner', ns)], [planner], 30.0)
            client = ros_node.node.create_client(PlanScan, f'{ns}/plan_scan')
            rh.wait_for(ros_node, client.service_is_ready, 15.0, 'plan_scan')
            req = PlanScan.Request(surfaces='both', method='model')
            req.casing.mesh_file = str(path)
            cpu0 = _cpu_s(planner.proc.pid)
            future = client.call_async(req)
            rh.wait_for(ros_node, lambda: future.done() or
                        _cpu_s(planner.proc.pid) - cpu0 >= 0.5, 60.0,
                        'the planner works on the request')
            in_flight = not future.done()
            code = planner.stop(sig, 60.0)
        problem = _clean(planner, code)
        TABLE.add(f'{sig.name} to planner mid-request ({len(mesh.faces)}-triangle mesh)',
                  (problem or 'exit 0, no traceback') +
                  f"; answered before exiting: {future.done()}")
        assert in_flight, 'the planner answered before 0.5 s of CPU: not a mid-request stop'
        assert not problem, planner.output()[-3000:]
