"""System test of the trigger chain (issue 5): planner + io node + simulator in /casescan.

The planner plans a small casing (one outer ring, fast scan moves) and latches the plan;
the simulator runs it with ``trigger_source:=io`` against the io node (heartbeat required,
the io node on its own clock,
the simulator at 2x real time). The test arms the module, runs ``execute_scan``, opens
the door mid-scan, resets, injects a heartbeat fault, resets again and lets the session
complete. Checks are on message order and on stamps of one clock (the simulated time),
never on wall-clock durations: the simulator's events on its stamps (simulated time), the
io node's on its own.
"""
import time
from typing import Any, List, Tuple

NS = '/casescan'
SIM_PARAMS = {'trigger_source': 'io', 'time_scale': 2.0, 'point_rate': 6000.0, 'seed': 3,
              'use_sim_time': False}
PLANNER_PARAMS = {'casing.height': 0.2, 'casing.with_features': False,
                  'plan.surfaces': 'outer', 'motion.speed': 0.2,
                  'plan.deflection_angles': [0.14]}
IO_PARAMS = {'require_heartbeat': True, 'heartbeat_timeout': 2.0}
#: Plan poses executed (from the end of the plan: a resumed run, about 15 scan moves).
TAIL = 36


def _stamp(msg: Any) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def test_trigger_chain_faults_reset_and_completion(launch_node: Any, ros_node: Any) -> None:
    from casescan_msgs.action import ExecuteScan
    from casescan_msgs.msg import IoEvent, IoState, ScanPlan, ScanProgress
    from casescan_msgs.srv import InjectFault
    from rclpy.action import ActionClient
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Bool
    from std_srvs.srv import SetBool, Trigger

    io = launch_node('casescan_io', 'io_node', namespace=NS, params=IO_PARAMS)
    planner = launch_node('casescan_planner', 'planner_node', namespace=NS,
                          params=PLANNER_PARAMS)
    sim = launch_node('casescan_scanner_sim', 'scanner_sim_node', namespace=NS,
                      params=SIM_PARAMS)
    io.wait_for_node(NS + '/casescan_io', 30.0)
    planner.wait_for_node(NS + '/casescan_planner', 30.0)
    sim.wait_for_node(NS + '/casescan_scanner_sim', 30.0)

    node = ros_node.node
    latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    # (DDS reception time, 'scan'|'trigger', level): ordered by when the samples reached this
    # process, not by when its executor ran the callbacks (a loaded test process takes the
    # waiting samples of both topics in subscription order)
    log: List[Tuple[int, str, bool]] = []
    events: List[Any] = []
    states: List[Any] = []
    status: List[Any] = []
    clouds: List[float] = []
    feedback: List[Any] = []
    node.create_subscription(
        Bool, NS + '/io/scanner/trigger',
        lambda m, info: log.append((info['received_timestamp'], 'trigger', m.data)), latched)
    node.create_subscription(
        Bool, NS + '/io/robot/scan_active',
        lambda m, info: log.append((info['received_timestamp'], 'scan', m.data)), 10)
    node.create_subscription(IoEvent, NS + '/io/events', events.append, latched)
    node.create_subscription(IoState, NS + '/io/state', states.append, 50)
    node.create_subscription(ScanProgress, NS + '/sim/status', status.append, 50)
    node.create_subscription(PointCloud2, NS + '/points', lambda m: clouds.append(_stamp(m)),
                             50)
    arm = node.create_client(SetBool, NS + '/io/arm')
    reset = node.create_client(Trigger, NS + '/io/reset')
    safety = node.create_client(SetBool, NS + '/io/set_safety')
    inject = node.create_client(InjectFault, NS + '/io/inject_fault')
    client = ActionClient(node, ExecuteScan, NS + '/execute_scan')
    assert ros_node.spin_until(client.server_is_ready, 20.0)
    # the heartbeat of the simulator's idle loop lets the module arm
    assert ros_node.spin_until(lambda: bool(states) and states[-1].robot_heartbeat_ok, 20.0)
    res = ros_node.call(arm, SetBool.Request(data=True))
    assert res.success, res.message
    assert ros_node.spin_until(lambda: states[-1].state == IoState.STATE_ARMED, 10.0)
    # the latched plan (not the bare scan_path) has reached the simulator
    assert ros_node.spin_until(lambda: bool(status) and 'scan_plan' in status[-1].message,
                               20.0), status[-1:]
    plans: List[Any] = []
    node.create_subscription(ScanPlan, NS + '/scan_plan', plans.append, latched)
    assert ros_node.spin_until(lambda: bool(plans), 10.0)
    start = len(plans[-1].poses) - TAIL
    assert start > 0
    log.clear()

    handle = ros_node.wait_future(client.send_goal_async(
        ExecuteScan.Goal(start_index=start),
        feedback_callback=lambda fb: feedback.append(fb.feedback.progress)), 10.0)
    assert handle.accepted
    result_future = handle.get_result_async()

    def rises(kind: str) -> int:
        return sum(1 for _, k, v in log if k == kind and v)

    # a few scan segments with the trigger, then open the door while acquiring
    assert ros_node.spin_until(lambda: rises('trigger') >= 4 and max(log)[1:] == ('trigger', True),
                               60.0), (log[-10:], sim.output()[-3000:], io.output()[-2000:])
    res = ros_node.call(safety, SetBool.Request(data=False))
    assert res.success, res.message
    assert ros_node.spin_until(lambda: states[-1].state == IoState.STATE_FAULT, 10.0)
    assert ros_node.spin_until(lambda: any(
        s.state == ScanProgress.STATE_PROTECTIVE_STOP for s in status), 10.0)
    assert ros_node.spin_until(lambda: states[-1].robot_protective_stop, 10.0)
    fault = [e for e in events if e.to_state == IoState.STATE_FAULT][0]
    assert fault.from_state == IoState.STATE_ACQUIRING and fault.fault == IoState.FAULT_SAFETY
    assert 'safety' in fault.cause
    # the trigger dropped within the switching latency (node clock = simulated time)
    ros_node.spin_for(0.3)
    low = [s for s in states if s.state == IoState.STATE_FAULT and not s.scanner_trigger]
    assert low and _stamp(low[0]) - _stamp(fault) <= 0.005 + 0.1
    assert [v for _, k, v in sorted(log) if k == 'trigger'][-1] is False
    # the robot halts: protective stop, the feedback says why
    stop = [s for s in status if s.state == ScanProgress.STATE_PROTECTIVE_STOP][0]
    assert 'protective stop' in stop.message and 'safety' in stop.message.lower()
    assert any('protective stop' in f.message for f in feedback)
    # latched: reset refused while the door is open
    res = ros_node.call(reset, Trigger.Request())
    assert not res.success and res.message
    ros_node.spin_for(1.0)
    assert states[-1].state == IoState.STATE_FAULT
    n_clouds_faulted = len(clouds)
    # close the door, reset, arm: the session resumes
    assert ros_node.call(safety, SetBool.Request(data=True)).success
    assert ros_node.spin_until(lambda: states[-1].safety_ok, 10.0)
    res = ros_node.call(reset, Trigger.Request())
    assert res.success, res.message
    # the robot leaves its protective stop once the module is out of FAULT; then arm
    assert ros_node.spin_until(lambda: not states[-1].robot_protective_stop, 10.0)
    assert ros_node.call(arm, SetBool.Request(data=True)).success
    resumed = len(status)
    assert ros_node.spin_until(lambda: any(s.state == ScanProgress.STATE_RUNNING
                                           for s in status[resumed:]), 10.0)
    resume = [x for x in status[status.index(stop):] if x.state == ScanProgress.STATE_RUNNING]
    assert resume
    # no points while faulted: none stamped (simulated time) after the frame where the robot
    # stopped and before the frame where it resumed
    assert _stamp(resume[0]) > _stamp(stop)
    assert not [c for c in clouds if _stamp(stop) < c < _stamp(resume[0])]
    assert len(clouds) >= n_clouds_faulted

    # a heartbeat fault (injected) also faults and stops the robot
    before = rises('trigger')
    assert ros_node.spin_until(lambda: rises('trigger') >= before + 2, 60.0)
    res = ros_node.call(inject, InjectFault.Request(kind='heartbeat', cause='test'))
    assert res.success, res.message
    assert ros_node.spin_until(lambda: states[-1].state == IoState.STATE_FAULT
                               and states[-1].fault == IoState.FAULT_HEARTBEAT, 10.0)
    # the robot makes a protective stop (its output reaches the module)
    assert ros_node.spin_until(lambda: states[-1].robot_protective_stop, 10.0)
    deadline = time.monotonic() + 10.0
    while not ros_node.call(reset, Trigger.Request()).success:
        assert time.monotonic() < deadline, states[-1].fault_cause
        ros_node.spin_for(0.2)
    assert ros_node.spin_until(lambda: not states[-1].robot_protective_stop, 10.0)
    assert ros_node.call(arm, SetBool.Request(data=True)).success

    # the session completes
    assert ros_node.spin_until(result_future.done, 120.0), (status[-1], states[-1],
                                                            sim.output()[-3000:])
    res = result_future.result().result
    assert res.success, res.message
    assert res.points > 0 and res.protective_stops >= 2
    ros_node.spin_for(0.5)

    # the trigger is high only inside scan segments: in arrival order every trigger rise
    # follows a scan start and every trigger fall comes before the next scan start
    scan_high = False
    trig_high = False
    for _, kind, value in sorted(log):
        if kind == 'scan':
            if value:
                assert not trig_high, 'trigger still high when the next scan segment started'
            scan_high = value
        else:
            if value:
                assert scan_high, 'trigger rose outside a scan segment'
            trig_high = value
    assert not trig_high
    # every fault-free scan segment raised the trigger once
    assert rises('trigger') >= rises('scan') - 2
    # events in order: consecutive sequence numbers, non-decreasing stamps
    seq = [e.sequence for e in events]
    assert seq == list(range(seq[0], seq[0] + len(seq)))
    stamps = [_stamp(e) for e in events]
    assert stamps == sorted(stamps)
    kinds = [e.fault for e in events if e.to_state == IoState.STATE_FAULT]
    assert kinds[:2] == [IoState.FAULT_SAFETY, IoState.FAULT_HEARTBEAT]
