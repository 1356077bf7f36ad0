"""Acceptance of issue 15 in a second cell (``config/cell_side.yaml``), through a session.

The side cell differs from the default in the robot's side and distance (-y, 2.2 m instead of
-x, 2.1 m), the tracker's place and height (3.0 m instead of 3.5 m) and an obstacle (a
cabinet beside the robot). ``casescan-session --cell`` plans ``optimized`` for that cell and
runs the plan in a simulator of that cell: both walls of the casing measured (>= 99.5 % of the
design surface within 1 mm, from the bag's points, independently of the report), no collision,
no tracking loss; the program the simulator ran is in ``<out>/program/``. The same plan sent to
a simulator of the default cell is refused, naming both cells.

Affordable in CI: the ``small`` casing (the paper's cone cut to 0.30 m, no features) at 60,000
points/s; the paper casing at the demo settings is in docs/cells.md (measured by hand).
"""
from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree

from casescan_common.testing import executable_path, ros_environment

#: Share of each wall's design surface (1 mm samples) with a measured point within 1 mm.
BAR = 0.995


def side_cell_file() -> Path:
    from casescan_bringup.session import share_dir
    return share_dir() / 'cell_side.yaml'


@pytest.mark.timeout(1800)
def test_session_in_a_second_cell_and_its_plan_refused_elsewhere(tmp_path, launch_node,
                                                                 ros_node):
    from casescan_bringup.core.coverage import INNER, OUTER, classify_points
    from casescan_bringup.core.report import casing_of_plan
    from casescan_bringup.session_bag import load_session
    from casescan_common.testing.rapid import parse_rapid
    from casescan_planner.core.cell import default_cell, load_cell

    from casescan_bringup.session import share_dir

    side = load_cell(str(side_cell_file()))
    assert side.identity.sha256 != default_cell().identity.sha256
    # optimized plans take minutes on a loaded 2-core machine: a longer plan_timeout
    config = yaml.safe_load((share_dir() / 'session.yaml').read_text())
    config['session']['plan_timeout'] = 1200.0
    config_file = tmp_path / 'session.yaml'
    config_file.write_text(yaml.safe_dump(config))
    out = tmp_path / 'session'
    argv = [str(executable_path('casescan_bringup', 'session')), '--out', str(out),
            '--config', str(config_file),
            '--casing', 'small', '--surfaces', 'both', '--method', 'optimized',
            '--cell', str(side_cell_file()), '--point-rate', '60000', '--time-scale', '0']
    log = tmp_path / 'session.stderr'
    with open(log, 'w') as err:
        proc = subprocess.run(argv, env=ros_environment(), stdout=subprocess.DEVNULL,
                              stderr=err, text=True, timeout=1700)
    assert proc.returncode == 0, log.read_text()[-4000:]
    summary = json.loads((out / 'report' / 'summary.json').read_text())
    sim = summary['simulation']
    assert sim['collisions'] == 0 and sim['tracking_losses'] == 0, sim
    assert sim['unreachable'] == 0, sim
    data = load_session(out / 'bag')
    plan = data.plan
    assert plan.cell is not None and plan.cell.sha256 == side.identity.sha256
    assert plan.positioner_yaw is not None
    # coverage of both walls from the bag's points (KD-tree, 1 mm), not the report's code
    casing = casing_of_plan(plan)
    labels = classify_points(data.points, casing)
    for wall, label in (('outer', OUTER), ('inner', INNER)):
        samples = casing.sample_surface(wall, 0.001).points
        tree = cKDTree(data.points[labels == label])
        dist, _ = tree.query(samples, distance_upper_bound=0.001)
        rate = float(np.isfinite(dist).mean())
        assert rate >= BAR, (wall, rate)
    # the program the simulator ran: the side cell's, every pose and turntable angle
    mod = parse_rapid((out / 'program' / f'{side.controller.module}.mod').read_text())
    targets = list(mod.robtargets().values())
    assert len(targets) == len(plan)
    np.testing.assert_allclose([t.position_mm for t in targets], plan.positions * 1000.0,
                               atol=0.01)
    np.testing.assert_allclose([t.extax[0] for t in targets],
                               np.degrees(plan.positioner_yaw), atol=0.01)

    # the same plan, sent to a simulator of the default cell: refused naming both cells
    from casescan_msgs.action import ExecuteScan
    from rclpy.action import ActionClient

    from casescan_planner.conversions import plan_to_msg

    node = launch_node('casescan_scanner_sim', 'scanner_sim_node',
                       params={'trigger_source': 'plan', 'time_scale': 0.0,
                               'point_rate': 60000.0})
    node.wait_for_node('/casescan_scanner_sim', 30.0)
    client = ActionClient(ros_node.node, ExecuteScan, 'execute_scan')
    assert ros_node.spin_until(client.server_is_ready, 15.0)
    goal = ExecuteScan.Goal()
    goal.plan = plan_to_msg(plan, ros_node.node.get_clock().now().to_msg(), 'workpiece')
    goal.time_scale = 0.0
    handle = ros_node.wait_future(client.send_goal_async(goal), 10.0)
    res = ros_node.wait_future(handle.get_result_async(), 60.0).result
    assert not res.success
    assert f"cell 'side cell' (sha256:{side.identity.short}" in res.message, res.message
    assert default_cell().identity.short in res.message, res.message
    assert node.running() and node.stop(signal.SIGTERM) == 0
