"""Benchmark: whether the recorder keeps up with PointCloud2 at 480,000 points/s.

Starts the recorder executable and a publisher process that sends PointCloud2 messages
(the simulator's layout: x, y, z, intensity float32 + ring uint16,
20 bytes a point) at ``--rate`` points/s in
``--frame-rate`` messages/s for ``--seconds`` of wall time, then stops the recorder with SIGTERM
and reads the bag back. Prints a table: sent, received, written, lost, queue depth, RSS.

    source setup.sh && python bench/bench_recorder.py [--rate 480000] [--seconds 10]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PUBLISHER = r'''
import sys, time, json
import numpy as np
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField
rate, frame_rate, seconds = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = rclpy.create_node('bench_cloud_publisher')
pub = node.create_publisher(PointCloud2, '/bench/points',
                            QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))
n = int(round(rate / frame_rate))
from casescan_scanner_sim.core.pointcloud import LAYOUT
rec = np.zeros(n, dtype=LAYOUT.dtype)
rec['x'] = np.random.default_rng(0).random(n)
msg = PointCloud2(height=1, width=n, point_step=LAYOUT.point_step,
                  row_step=LAYOUT.row_step(n), is_dense=True)
msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
              for f in LAYOUT.fields]
msg.data = rec.tobytes()
end = time.monotonic() + 20
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
sent = 0
start = time.monotonic()
while time.monotonic() - start < seconds:
    due = start + sent / frame_rate
    now = time.monotonic()
    if due > now:
        time.sleep(due - now)
    msg.header.stamp.sec = sent
    pub.publish(msg)
    sent += 1
elapsed = time.monotonic() - start
time.sleep(1.0)
print(json.dumps({'sent': sent, 'points_per_msg': n, 'elapsed': elapsed}))
node.destroy_node()
rclpy.shutdown()
'''


def main() -> int:
    """Run the benchmark and print its table."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rate', type=float, default=480000.0, help='points/s')
    p.add_argument('--frame-rate', type=float, default=60.0, help='messages/s')
    p.add_argument('--seconds', type=float, default=10.0, help='wall time of publishing')
    args = p.parse_args()
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', '71')
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    from ament_index_python.packages import get_package_prefix

    recorder = Path(get_package_prefix('casescan_bringup')) / 'lib' / 'casescan_bringup' / \
        'recorder'
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'bag'
        rec = subprocess.Popen(
            [str(recorder), '--ros-args', '-p', f'bag_path:={bag}', '-p',
             'topics:=[/bench/points]', '-p', 'types:=[sensor_msgs/msg/PointCloud2]',
             '-p', 'status_period:=0.5'],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            time.sleep(2.0)
            t0 = time.monotonic()
            out = subprocess.run([sys.executable, '-c', PUBLISHER, str(args.rate),
                                  str(args.frame_rate), str(args.seconds)], env=env,
                                 capture_output=True, text=True, timeout=args.seconds + 60)
            if out.returncode != 0:
                print(out.stderr, file=sys.stderr)
                return 1
            pub = json.loads(out.stdout.strip().splitlines()[-1])
            time.sleep(1.0)
            rec.send_signal(signal.SIGTERM)
            rec.wait(60)
            close_s = time.monotonic() - t0 - pub['elapsed']
        finally:
            if rec.poll() is None:
                rec.kill()
                rec.wait()
        summary = json.loads((bag / 'recorder_summary.json').read_text())
        from rosbags.highlevel import AnyReader

        with AnyReader([bag]) as reader:
            in_bag = sum(c.msgcount for c in reader.connections)
        size = sum(f.stat().st_size for f in bag.glob('*.mcap'))
    received = sum(summary['received'].values())
    rows = [
        ('point rate (points/s)', f'{args.rate:.0f}'),
        ('message rate (Hz) x points/message', f"{args.frame_rate:g} x {pub['points_per_msg']}"),
        ('publishing wall time (s)', f"{pub['elapsed']:.2f}"),
        ('messages sent', str(pub['sent'])),
        ('messages received by the recorder', str(received)),
        ('messages in the bag', str(in_bag)),
        ('lost (sent - in bag)', str(pub['sent'] - in_bag)),
        ('dropped by the queue bound', str(sum(summary['dropped'].values()))),
        ('max queue depth (messages)', str(summary['max_queue_depth'])),
        ('max queued (MiB)', f"{summary['max_queue_bytes'] / 2**20:.1f}"),
        ('recorder RSS at the end (MiB)', f"{summary['rss_mb']:.0f}"),
        ('bag throughput (MB/s)', f"{size / 1e6 / pub['elapsed']:.1f}"),
        ('publish end -> bag closed (s)', f'{close_s:.2f}'),
    ]
    width = max(len(k) for k, _ in rows)
    print('bench_recorder:')
    for k, v in rows:
        print(f'  {k:<{width}}  {v}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
