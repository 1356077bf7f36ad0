"""A recorded session's scene and time line, read back from the bag (issue 19 acceptance).

One short session of the small casing (the runner, every node, the recorder; the simulator
as fast as possible, so simulated time runs well ahead of the wall clock). From its bag:

- ``/tf``, ``/tf_static`` and ``robot_description`` are there, the description is the URDF
  of the simulated robot, and the scanner pose composed from TF (world -> ... -> tool0 ->
  scanner, world -> positioner_base -> workpiece) equals every ``scanner_pose`` within the
  tracker's noise (3e-5 m, 5e-6 rad per axis);
- one time line: every header stamp of every message lies within ``TOLERANCE`` of the
  recorder's receive time, and every receive time within the bag's ``/clock`` range; the
  session ran ahead of the wall clock by far more than the tolerance, so a wall-clock stamp
  (the io node off ``use_sim_time``) cannot pass.

``CASESCAN_SCENE_BAG=<bag dir>`` also checks that bag (e.g. the demo's).
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

import support.scene as sc
from test_session_system import finish, start_session

#: Largest header stamp - receive time allowed, simulated s (DDS and queue latency, scaled
#: by how far the simulator runs ahead of real time).
TOLERANCE = 3.0
#: Tracker noise bounds (sigma 3e-5 m and 5e-6 rad per axis, 6 sigma of the 3D norm).
POSITION_BOUND = 6 * 3e-5 * np.sqrt(3)
ANGLE_BOUND = 6 * 5e-6 * np.sqrt(3)


def check_bag(bag: Path) -> dict:
    """Every scene and time-line check on one session bag; returns figures for the log."""
    from casescan_scanner_sim.core.robot_model import DEFAULT_SCANNER_MOUNT, build_urdf

    data = sc.SceneBag.read(bag)
    for topic in ('/tf', '/tf_static', 'robot_description', 'scanner_pose', 'joint_states',
                  'points', 'io/state', '/clock'):
        assert data.messages.get(topic), f'{topic} missing from the bag'
    assert data.types['/tf'] == data.types['/tf_static'] == 'tf2_msgs/msg/TFMessage'
    description = data.messages['robot_description'][-1][1].data
    assert description == build_urdf(DEFAULT_SCANNER_MOUNT)
    errors = sc.scanner_pose_errors(data)
    assert len(errors) >= 100
    assert errors[:, 0].max() < POSITION_BOUND, errors[:, 0].max()
    assert errors[:, 1].max() < ANGLE_BOUND, errors[:, 1].max()
    # the noise is there (a TF that merely copied scanner_pose would show none)
    assert errors[:, 0].mean() > 1e-6

    line = sc.time_line(data)
    c0, c1 = line['clock']
    bad = {}
    for topic, t in line['topics'].items():
        r0, r1 = t['receive']
        if r0 < c0 - TOLERANCE or r1 > c1 + TOLERANCE:
            bad[topic] = f'receive times {r0:.3f}..{r1:.3f} outside /clock {c0:.3f}..{c1:.3f}'
        if t['offset'] is not None and max(abs(t['offset'][0]), abs(t['offset'][1])) \
                > TOLERANCE:
            bad[topic] = f'stamp - receive {t["offset"][0]:.3f}..{t["offset"][1]:.3f} s'
    assert not bad, bad
    assert line['clock_receive_offset'] < TOLERANCE
    return {'poses': len(errors), 'max_position_error_m': float(errors[:, 0].max()),
            'max_angle_error_rad': float(errors[:, 1].max()), 'clock': (c0, c1)}


def test_session_bag_has_the_scene_on_one_time_line(tmp_path: Path) -> None:
    out = tmp_path / 'session'
    t0 = time.monotonic()
    proc = start_session(out)
    code, _, err = finish(proc, 900)
    wall = time.monotonic() - t0
    assert code == 0, err[-4000:]
    figures = check_bag(out / 'bag')
    c0, c1 = figures['clock']
    # the oracle can tell the clocks apart: simulated time ran ahead of the whole runner's
    # wall time by far more than the tolerance
    assert (c1 - c0) - wall > 5 * TOLERANCE, (c1 - c0, wall)


@pytest.mark.skipif(not os.environ.get('CASESCAN_SCENE_BAG'),
                    reason='set CASESCAN_SCENE_BAG to a session bag (e.g. the demo\'s)')
def test_given_bag_has_the_scene_on_one_time_line() -> None:
    figures = check_bag(Path(os.environ['CASESCAN_SCENE_BAG']))
    print(figures)
