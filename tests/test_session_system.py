"""System tests of the session runner: a short recorded session, and Ctrl-C during one."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from casescan_common.testing import executable_path, ros_environment

ARGS = ['--casing', 'small', '--surfaces', 'outer', '--point-rate', '20000',
        '--time-scale', '0']


def start_session(out: Path, *extra: str) -> subprocess.Popen:
    argv = [str(executable_path('casescan_bringup', 'session')), '--out', str(out), *ARGS,
            *extra]
    return subprocess.Popen(argv, env=ros_environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        return Path(f'/proc/{pid}/stat').read_text().split()[2] != 'Z'
    except OSError:
        return False


def finish(proc: subprocess.Popen, timeout: float) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f'session did not finish in {timeout} s:\n{err[-3000:]}')
    return proc.returncode, out, err


def test_ctrl_c_leaves_a_readable_bag_and_no_processes(tmp_path):
    from casescan_bringup.session_bag import load_session

    out = tmp_path / 'session'
    proc = start_session(out, '--no-report')
    lines = []
    end = time.monotonic() + 90
    assert proc.stderr is not None
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if 'I/O armed' in line or 'scan started' in line:
            break
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail('session did not get to arming:\n' + ''.join(lines))
    proc.send_signal(signal.SIGINT)
    code, _, err = finish(proc, 90)
    assert code == 130, ''.join(lines) + err
    assert 'interrupted by SIGINT' in err
    pids = json.loads((out / 'pids.json').read_text())
    assert set(pids) == {'recorder', 'io', 'sim', 'planner'}
    assert [k for k, pid in pids.items() if alive(pid)] == []
    data = load_session(out / 'bag')
    assert not data.recovered  # closed cleanly by SIGTERM from the runner
    assert data.plan is not None and len(data.plan.positions) > 0


def test_short_session_records_everything_and_reports_coverage(tmp_path):
    from casescan_bringup.core.coverage import OUTER, classify_points
    from casescan_bringup.core.report import casing_of_plan
    from casescan_bringup.session_bag import load_session

    out = tmp_path / 'session'
    code, stdout, err = finish(start_session(out), 600)
    assert code == 0, err[-4000:]
    assert 'reconstruction rate outer' in stdout
    summary = json.loads((out / 'report' / 'summary.json').read_text())
    rec = json.loads((out / 'bag' / 'recorder_summary.json').read_text())
    data = load_session(out / 'bag')
    # Nothing lost: what the recorder received is in the bag, nothing dropped.
    assert sum(rec['dropped'].values()) == 0
    assert {t: n for t, n in rec['received'].items() if n} == \
        {t: n for t, n in data.topic_counts.items() if n}
    assert data.malformed_clouds == 0 and len(data.points) > 0
    # The simulator's point count (sim/status) equals the points in the bag.
    final = [s for s in data.status if s['state'] != 0][-1]  # idle status follows the goal
    assert final['points'] == len(data.points)
    # Coverage computed independently from the bag's points.
    casing = casing_of_plan(data.plan)
    pts = data.points[classify_points(data.points, casing) == OUTER]
    samples = casing.sample_surface('outer', 0.001).points
    dist, _ = cKDTree(pts).query(samples, distance_upper_bound=0.001)
    rate = float(np.isfinite(dist).mean())
    assert summary['coverage']['outer']['reconstruction_rate'] == pytest.approx(rate, abs=1e-9)
