"""A recorded session's scene and time line, read back from the bag (issue 19 acceptance).

One short session of the small casing (the runner, every node, the recorder; the last rings
of the plan, the simulator as fast as possible, its time line starting at ``CLOCK_START``, 25
years before the wall clock). From its bag:

- ``/tf``, ``/tf_static`` and ``robot_description`` are there, the description is the URDF
  of the simulated robot, and the scanner pose composed from TF (world -> ... -> tool0 ->
  scanner, world -> positioner_base -> workpiece) equals every ``scanner_pose`` within the
  tracker's noise (3e-5 m, 5e-6 rad per axis);
- one time line: every header stamp of every message (and every /clock value) lies between
  ``LAG`` before and ``EARLY`` after the recorder's receive time, and every receive time in
  the bag's simulated span (first /clock to the latest stamp); the
  time line starts at ``CLOCK_START``, so a wall-clock stamp (a node off ``use_sim_time``,
  or a recorder stamping wall time) is off by 25 years and cannot pass.

``CASESCAN_SCENE_BAG=<bag dir>`` also checks that bag (e.g. the demo's).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import support.scene as sc
from test_session_system import finish, start_session

#: Largest header stamp - receive time allowed, simulated s: a message is not received
#: before it is stamped, but the recorder's copy of the clock (its /clock subscription,
#: depth 1) may trail the simulator by DDS latency.
EARLY = 1.0
#: Largest receive time - header stamp allowed, simulated s: the recorder works through a
#: backlog on a loaded machine (3.6 s seen at load 15) while its clock is the newest /clock.
LAG = 20.0
#: First pose of the session (the small casing's plan has 229 poses).
START_INDEX = 190
#: Tracker noise bounds (sigma 3e-5 m and 5e-6 rad per axis, 6 sigma of the 3D norm).
POSITION_BOUND = 6 * 3e-5 * np.sqrt(3)
ANGLE_BOUND = 6 * 5e-6 * np.sqrt(3)


def check_bag(bag: Path, sample: int = 50) -> dict:
    """Every scene and time-line check on one session bag; returns figures for the log.

    :param sample: decode every ``sample``-th message in full (all stamps are checked).
    """
    from casescan_scanner_sim.core.robot_model import DEFAULT_SCANNER_MOUNT, build_urdf

    data = sc.SceneBag.read(bag, sample=sample)
    for topic in ('/tf', '/tf_static', 'robot_description', 'scanner_pose', 'joint_states',
                  'points', 'io/state', '/clock'):
        assert len(data.times.get(topic, ())), f'{topic} missing from the bag'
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
    c0 = line['clock'][0]
    c1 = max([line['clock'][1]] + [t['stamps'][1] for t in line['topics'].values()
                                   if t['stamps'] is not None])
    bad = {}
    for topic, t in line['topics'].items():
        r0, r1 = t['receive']
        if r0 < c0 - EARLY or r1 > c1 + EARLY:
            bad[topic] = f'receive times {r0:.3f}..{r1:.3f} outside {c0:.3f}..{c1:.3f}'
        if t['offset'] is not None and not -LAG <= t['offset'][0] <= t['offset'][1] <= EARLY:
            bad[topic] = f'stamp - receive {t["offset"][0]:.3f}..{t["offset"][1]:.3f} s'
    assert not bad, bad
    return {'poses': len(errors), 'max_position_error_m': float(errors[:, 0].max()),
            'max_angle_error_rad': float(errors[:, 1].max()), 'clock': (c0, c1)}


#: The simulated time line starts here (2001-09-09): 25 years before any wall-clock stamp, so
#: a stamp off the simulated line (a node on the wall clock) is off by far more than any
#: latency, however slowly the simulator runs on a loaded machine.
CLOCK_START = 1.0e9


def session_config(tmp: Path) -> Path:
    """The shipped runner config with a simulator params file that sets ``clock_start``."""
    import yaml

    config_dir = sc.SRC / 'casescan_bringup' / 'config'
    config = yaml.safe_load((config_dir / 'session.yaml').read_text())
    sim = yaml.safe_load((config_dir / 'scanner_sim.yaml').read_text())
    for section in sim.values():
        section['ros__parameters']['clock_start'] = CLOCK_START
    sim_file = tmp / 'scanner_sim.yaml'
    sim_file.write_text(yaml.safe_dump(sim))
    config['session']['nodes']['sim']['params_file'] = str(sim_file)
    path = tmp / 'session.yaml'
    path.write_text(yaml.safe_dump(config))
    return path


@pytest.mark.timeout(900)
def test_session_bag_has_the_scene_on_one_time_line(tmp_path: Path) -> None:
    out = tmp_path / 'session'
    # the last rings of the small casing's plan only: a short session
    proc = start_session(out, '--no-report', '--config', str(session_config(tmp_path)),
                         '--start-index', str(START_INDEX))
    code, _, err = finish(proc, 800)
    assert code == 0, err[-4000:]
    figures = check_bag(out / 'bag', sample=5)
    c0, c1 = figures['clock']
    # the bag's time line is the simulator's: it starts at clock_start
    assert CLOCK_START <= c0 < CLOCK_START + 120.0, c0
    assert c1 - c0 > 10.0


@pytest.mark.skipif(not os.environ.get('CASESCAN_SCENE_BAG'),
                    reason='set CASESCAN_SCENE_BAG to a session bag (e.g. the demo\'s)')
def test_given_bag_has_the_scene_on_one_time_line() -> None:
    figures = check_bag(Path(os.environ['CASESCAN_SCENE_BAG']))
    print(figures)
