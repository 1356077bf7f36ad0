"""The session runner's ROS-free parts: its run log, the recorder-loss account, the supervisor
and the session runs in the report (written once, through the report's API)."""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from casescan_bringup.session_bag import report_from_bag  # noqa: E402
from casescan_bringup.core.session_runs import RunLog, recorder_loss  # noqa: E402
from casescan_bringup.core.supervisor import Supervisor  # noqa: E402
from helpers import SMALL, small_cone, write_session_bag  # noqa: E402

SLEEPER = [sys.executable, '-c', 'import time; print("up", flush=True); time.sleep(60)']
STUBBORN = [sys.executable, '-c', 'import signal, time; signal.signal(signal.SIGTERM, '
            'signal.SIG_IGN); print("up", flush=True); time.sleep(60)']


def resumed_log() -> RunLog:
    """Two runs: the first dies after feedback at pose 40, the second completes."""
    runs = RunLog()
    runs.start(0, recorded_before=0)
    runs.progress(12, 1000)
    runs.progress(40, 5000)          # moving to pose 40: pose 39 completed
    resume = runs.died(-9)
    runs.runs[0]['ended_wall'] = 100.0
    runs.start(resume, recorded_before=37)
    runs.runs[1]['started_wall'] = 102.5
    runs.progress(80, 4000)
    runs.finished(True, 'done', points=9000, frames=120, last_completed=99)
    return runs


def test_run_log_rows_gaps_and_resume_index() -> None:
    runs = resumed_log()
    rows = runs.rows()
    assert rows[0] == {'start_index': 0, 'last_completed': 39, 'pose_index': 40,
                       'points': 5000, 'frames': None,
                       'outcome': 'simulator died (exit code -9)'}
    assert rows[1]['start_index'] == 39                     # the interrupted segment again
    assert rows[1]['rerun_poses'] == [39, 40] and rows[1]['gap_s'] == 2.5
    assert rows[1]['outcome'] == 'completed: done' and rows[1]['last_completed'] == 99
    assert runs.last['recorded_before'] == 37 and len(runs) == 2
    single = RunLog()
    single.start(5, 0)
    single.progress(3, 10)                                  # never below the start
    assert single.rows() == [{'start_index': 5, 'last_completed': 5, 'pose_index': 3,
                              'points': 10, 'frames': None, 'outcome': 'running'}]


def test_recorder_loss_account() -> None:
    status = {'received': {'/ns/points': 30, '/ns/io/state': 10},
              'written': {'/ns/points': 28, '/ns/io/state': 10}}
    lost = recorder_loss(-9, status, {'/ns/points': 25, '/ns/io/state': 9}, 1234,
                         '/ns/points', 77000)
    assert lost['recovered'] and lost['messages_in_bag'] == 34
    assert lost['clouds_in_bag'] == 25 and lost['clouds_received_at_last_status'] == 30
    assert lost['received_at_last_status'] == 40 and lost['written_at_last_status'] == 38
    assert lost['truncated_bytes'] == 1234 and lost['points_measured_by_the_simulator'] == 77000
    assert not recorder_loss(1, {}, None, 0, '/ns/points', 0)['recovered']


def test_supervisor_start_dead_restart_stop_order(tmp_path) -> None:
    sup = Supervisor(dict(os.environ), tmp_path / 'logs', tmp_path / 'pids.json')
    sup.start('recorder', 'rec', SLEEPER)
    sup.start('sim', 'sim', SLEEPER)
    sup.start('planner', 'plan', STUBBORN)
    with pytest.raises(ValueError, match='already supervised'):
        sup.start('sim', 'sim', SLEEPER)
    pids = json.loads((tmp_path / 'pids.json').read_text())
    assert list(pids) == ['recorder', 'sim', 'planner']
    end = time.monotonic() + 20
    while not all('up' in c.output() for c in sup.children):
        assert time.monotonic() < end
        time.sleep(0.05)
    assert sup.dead() is None
    os.kill(sup.child('sim').pid, signal.SIGKILL)
    end = time.monotonic() + 10
    while sup.dead() is None:
        assert time.monotonic() < end
        time.sleep(0.02)
    assert sup.dead().label == 'sim' and sup.dead().returncode == -signal.SIGKILL
    new = sup.restart('sim', 'sim.restart1.log')
    assert new.log == tmp_path / 'logs' / 'sim.restart1.log' and new.running()
    assert [c.label for c in sup.children] == ['recorder', 'sim', 'planner']
    assert json.loads((tmp_path / 'pids.json').read_text())['sim'] == new.pid
    assert (tmp_path / 'logs' / 'sim.log').exists()          # the old log is kept
    codes = sup.stop(0.5, order=['planner', 'sim'])
    assert list(codes) == ['planner', 'sim', 'recorder']
    assert codes == {'planner': -signal.SIGKILL, 'sim': -signal.SIGTERM,
                     'recorder': -signal.SIGTERM}
    assert sup.dead() is not None and not any(c.running() for c in sup.children)


def test_report_carries_the_session_runs(tmp_path) -> None:
    casing = small_cone()
    pts = np.vstack([casing.sample_surface(s, 0.002).points for s in ('outer', 'inner')])
    write_session_bag(tmp_path / 'bag', pts, SMALL)
    rows = resumed_log().rows()
    lost = {'exit_code': -9, 'messages_in_bag': 321}
    _, files = report_from_bag(tmp_path / 'bag', tmp_path / 'report', spacing=0.004,
                               cell=0.01, ply=False, session_runs=rows, recorder_lost=lost)
    md = files['markdown'].read_text()
    section = md[md.index('## Session runs'):md.index('## Figures')]
    lines = [ln for ln in section.splitlines() if ln.startswith('| ')]
    assert lines[1:] == ['| 1 | 0 | 39 | 5000 |  |  | simulator died (exit code -9) |',
                         '| 2 | 39 | 99 | 9000 | 2.5 | 39..40 | completed: done |']
    assert 'Recorder died (exit code -9): the bag keeps 321 messages' in section
    summary = json.loads(files['summary'].read_text())
    assert summary['session_runs'] == json.loads(json.dumps(rows))
    assert summary['recorder_lost'] == lost
    _, plain = report_from_bag(tmp_path / 'bag', tmp_path / 'plain', spacing=0.004,
                               cell=0.01, ply=False)
    assert '## Session runs' not in plain['markdown'].read_text()
    assert 'session_runs' not in json.loads(plain['summary'].read_text())


def test_one_cell_file_for_planner_and_simulator(tmp_path, monkeypatch) -> None:
    """session.cell_file (--cell): validated at load (naming the field), given to planner and
    simulator as an absolute path; the simulator writes its program into program_dir."""
    from casescan_bringup.core.sessionconf import load_config
    from casescan_bringup.errors import SessionError
    from casescan_bringup.session import node_commands, share_dir

    config_dir = share_dir()
    side = config_dir / 'cell_side.yaml'
    monkeypatch.chdir(config_dir)                        # a relative path is resolved
    config = load_config(config_dir / 'session.yaml', {'cell_file': 'cell_side.yaml'})
    assert config['session']['cell_file'] == str(side.resolve())
    commands = {label: argv for label, _, argv in node_commands(
        config, '/t', tmp_path / 'bag', config_dir, tmp_path / 'program')}

    def params(argv):
        return [argv[i + 1] for i, a in enumerate(argv) if a == '-p']

    assert f"cell_file:='{side.resolve()}'" in params(commands['planner'])
    assert f"cell_file:='{side.resolve()}'" in params(commands['sim'])
    assert f"program_dir:='{tmp_path / 'program'}'" in params(commands['sim'])
    default = load_config(config_dir / 'session.yaml')
    sim = params(dict((k, a) for k, _, a in node_commands(default, '/t', tmp_path / 'bag',
                                                          config_dir))['sim'])
    assert "cell_file:=''" in sim and not any(p.startswith('program_dir') for p in sim)
    bad = tmp_path / 'bad_cell.yaml'
    bad.write_text('name: bad\nrobot: {base_xyz: [0, 1]}\n')
    with pytest.raises(SessionError, match=r'session\.cell_file: .*robot\.base_xyz'):
        load_config(config_dir / 'session.yaml', {'cell_file': str(bad)})
    with pytest.raises(SessionError, match='cannot read cell file'):
        load_config(config_dir / 'session.yaml', {'cell_file': str(tmp_path / 'none.yaml')})


@pytest.mark.parametrize('time_scale, follows', [(0.0, True), (4.0, True), (1.0, False)])
def test_one_time_base_for_the_session(tmp_path, time_scale, follows) -> None:
    """Off real time the simulator publishes /clock: recorder, io and planner follow it
    (use_sim_time), the simulator never does (it is the clock)."""
    from casescan_bringup.core.sessionconf import load_config
    from casescan_bringup.session import node_commands, share_dir

    config = load_config(share_dir() / 'session.yaml', {'time_scale': time_scale})
    commands = {label: argv for label, _, argv in node_commands(
        config, '/t', tmp_path / 'bag', share_dir())}
    assert set(commands) == {'recorder', 'io', 'sim', 'planner'}
    for label, argv in commands.items():
        params = [argv[i + 1] for i, a in enumerate(argv) if a == '-p']
        expected = follows and label != 'sim'
        assert f'use_sim_time:={str(expected).lower()}' in params, (label, params)
