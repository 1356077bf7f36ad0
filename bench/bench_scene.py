"""Benchmark: what publishing the scene (/tf at the state rate) costs the simulator per frame.

Runs the paper session's first ``--sim-time`` simulated seconds through ``ScanExecutor``
(world, kinematics, tracker, native laser at ``--rate`` points/s; the simulator node's loop
without ROS), then, for the same frames and in the same process, each per-frame publication
of the node's state with a real rclpy publisher and a subscriber in a second node (so DDS
serializes and delivers): ``joint_states`` (as the node builds it), ``/tf`` as the node
publishes it (``CellScene.dynamic`` + ``TfEncoder`` + ``publish(bytes)``), and ``/tf`` the
straightforward way (a ``TFMessage`` of seven ``TransformStamped`` built and published per
frame). Prints microseconds per frame and the share of the simulation's own cost per frame,
side by side in one run (the ratios hold on a loaded machine).

    source setup.sh && python bench/bench_scene.py [--sim-time 20] [--rate 60000]
"""
from __future__ import annotations

import argparse
import os
import time
from typing import Callable, List, Optional

import numpy as np

from casescan_planner.core.casing import paper_casing
from casescan_planner.core.plan import paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim import conversions as cv
from casescan_scanner_sim.core import executor as ex
from casescan_planner.core.cell import default_cell
from casescan_scanner_sim.core.kinematics import OPWKinematics
from casescan_scanner_sim.core.laser import LaserScanner
from casescan_scanner_sim.core.robot_model import JOINT_NAMES, build_urdf
from casescan_scanner_sim.core.scene import CellScene, FrameTransform
from casescan_scanner_sim.core.tracker import TrackerModel
from casescan_scanner_sim.core.world import SimWorld


def simulate(sim_time: float, rate: float) -> tuple:
    """Run the executor; return (wall s, frames, joints (F, 6), yaw (F,), stamps (F,))."""
    casing = paper_casing()
    plan = plan_scan(casing, paper_scanner(), paper_options(4, surfaces='both'))
    layout = default_cell()
    mesh = casing.mesh(0.005)
    world = SimWorld(layout, mesh, collision_spacing=0.01)
    laser = LaserScanner(mesh, paper_scanner())
    runner = ex.ScanExecutor(plan, layout, laser, TrackerModel(layout.tracker),
                             OPWKinematics(), world,
                             options=ex.ExecutorOptions(point_rate=rate, seed=1))
    q, yaw, t = [], [], []
    t0 = time.perf_counter()
    for fr in runner.frames():
        q.append(fr.joints)
        yaw.append(fr.yaw)
        t.append(fr.sim_time)
        if fr.sim_time >= sim_time:
            break
    wall = time.perf_counter() - t0
    world.close()
    laser.close()
    return wall, len(q), np.array(q), np.array(yaw), np.array(t), layout


def time_per_frame(fn: Callable[[int], None], frames: int, repeat: int) -> float:
    """Best of ``repeat`` passes over the frames, microseconds per frame."""
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        for k in range(frames):
            fn(k)
        best = min(best, (time.perf_counter() - t0) / frames)
    return best * 1e6


def main(argv: Optional[List[str]] = None) -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--sim-time', type=float, default=20.0, help='simulated seconds to run')
    ap.add_argument('--rate', type=float, default=60000.0, help='laser points/s')
    ap.add_argument('--repeat', type=int, default=3, help='passes per publication kind')
    args = ap.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
    wall, frames, q, yaw, stamps, layout = simulate(args.sim_time, args.rate)
    sim_us = wall / frames * 1e6

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from tf2_msgs.msg import TFMessage

    rclpy.init()
    pub_node = rclpy.create_node('bench_scene_pub')
    sub_node = rclpy.create_node('bench_scene_sub')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub_tf = pub_node.create_publisher(TFMessage, '/bench/tf', qos)
    pub_js = pub_node.create_publisher(JointState, '/bench/joint_states', qos)
    received = {'tf': 0, 'js': 0}
    sub_node.create_subscription(TFMessage, '/bench/tf',
                                 lambda m: received.__setitem__('tf', received['tf'] + 1), qos)
    sub_node.create_subscription(JointState, '/bench/joint_states',
                                 lambda m: received.__setitem__('js', received['js'] + 1), qos)
    deadline = time.monotonic() + 10.0
    while (pub_tf.get_subscription_count() == 0 or pub_js.get_subscription_count() == 0) \
            and time.monotonic() < deadline:
        rclpy.spin_once(sub_node, timeout_sec=0.05)

    scene = CellScene(layout, build_urdf(layout.scanner_mount))
    encoder = cv.TfEncoder(scene.dynamic_frames())
    pairs = scene.dynamic_frames()

    def joint_states(k: int) -> None:
        pub_js.publish(cv.joint_state_msg(q[k], JOINT_NAMES, cv.time_msg(stamps[k])))

    def tf_encoded(k: int) -> None:
        trans, quats = scene.dynamic(q[k], yaw[k])
        pub_tf.publish(encoder.encode(stamps[k], trans, quats))

    def tf_messages(k: int) -> None:
        trans, quats = scene.dynamic(q[k], yaw[k])
        from casescan_planner.core import transforms as tf
        pub_tf.publish(cv.tf_msg([FrameTransform(p, c, tf.pose_matrix(t, r)) for (p, c), t, r
                                  in zip(pairs, trans, quats)], cv.time_msg(stamps[k])))

    def dynamic_only(k: int) -> None:
        scene.dynamic(q[k], yaw[k])

    rows = [('joint_states (message)', time_per_frame(joint_states, frames, args.repeat)),
            ('/tf: CellScene.dynamic only', time_per_frame(dynamic_only, frames, args.repeat)),
            ('/tf as published (encoded bytes)', time_per_frame(tf_encoded, frames,
                                                                args.repeat)),
            ('/tf as TFMessage objects', time_per_frame(tf_messages, frames, args.repeat))]
    rclpy.spin_once(sub_node, timeout_sec=0.5)
    pub_node.destroy_node()
    sub_node.destroy_node()
    rclpy.shutdown()
    print(f'paper session, first {stamps[-1]:.1f} s simulated: {frames} frames at '
          f'{args.rate:.0f} points/s, simulation {sim_us:.0f} us per frame '
          f'({frames / wall:.0f} frames/s wall)')
    print(f"{'per state frame':34} {'us':>8} {'of the simulation':>18}")
    for name, us in rows:
        print(f'{name:34} {us:8.1f} {100 * us / sim_us:17.2f} %')
    print(f"ratio TFMessage objects / encoded: {rows[3][1] / rows[2][1]:.1f}")


if __name__ == '__main__':
    main()
