"""System tests of the session runner: a short recorded session, and Ctrl-C during one."""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from casescan_common.testing import executable_path, ros_environment

ARGS = ['--casing', 'small', '--surfaces', 'outer', '--point-rate', '20000',
        '--time-scale', '0']


def start_session(out: Path, *extra: str, args: list[str] = ARGS) -> subprocess.Popen:
    argv = [str(executable_path('casescan_bringup', 'session')), '--out', str(out), *args,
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
    # the bag holds the plan the runner announced, for the casing it was asked for
    announced = [ln for ln in lines if '] plan: ' in ln]
    assert len(announced) == 1, ''.join(lines)
    found = re.findall(r'plan: (\d+) rings, (\d+) poses', announced[0])
    rings, poses = (int(w) for w in found[0])
    assert data.plan is not None, data.plan_error
    assert (len(data.plan.rings), len(data.plan.positions)) == (rings, poses)
    assert {r.surface for r in data.plan.rings} == {'outer'}
    assert data.plan.casing.height == 0.30 and not data.plan.casing.features


# The featured session. Casing: the paper's cone (R0 = 0.425 m, tan(beta) = 1/8, 4 mm wall)
# cut to 0.25 m, the lowest height that keeps the paper's feature layout
# (`scaled_paper_features`: 40 mm lands, two ribs, 36 pockets milled to 2 mm, 4 bosses 8 mm
# thick), so one ring per wall covers it (slant 0.252 m < the 0.275 m field): 2 rings, 153
# poses, 174 s planned, 2.5 M points at 20,000 points/s -- cheaper than the featureless
# 0.30 m outer-wall session this test replaced (2 rings, 292 s planned; 3 min here at load 10).
# Point rate and report settings: the inner ring's path radius is 0.14 m for a 0.44 m wall,
# so the footprint sweeps the inner wall 3.1x faster than the scan speed and the inner wall
# gets a quarter of the outer's density (73 vs 303 points/cm^2 at 20,000 points/s). The
# shipped settings (60,000 points/s, 1 mm tolerance, 5 mm cells) give 100.00 % / 99.43 % and
# -0.1 / 11.8 / 30.8 um (measured), but cost 9 min. At a third of the rate the same number
# of points per tolerance disc and per cell needs sqrt(3) x the tolerance and 2 x the cell
# (areas 3x and 4x): 1.75 mm and 10 mm give 100.00 % / 99.55 % and -0.2 / 10.6 / 22.7 um
# (measured), so the bars below keep their meaning and their margin; at 1 mm the inner wall
# has 84.8 %, which shows the bar is not slack.
FEATURED_CASING = {'bottom_radius': 0.425, 'height': 0.25,
                   'cone_angle': 0.12435499454676144, 'wall_thickness': 0.004,
                   'with_features': True}
FEATURED_ARGS = ['--casing', 'featured_band', '--surfaces', 'both', '--point-rate', '20000',
                 '--time-scale', '0']
FEATURED_REPORT = {'spacing': 0.001, 'tolerance': 0.00175, 'cell': 0.01}
#: Samples per wall of the oracle's coverage: binomial standard error 0.07 % at 99.5 %.
ORACLE_SAMPLES = 10000
#: Quality bars (issue 20): coverage of each wall, thickness error off feature edges.
MIN_COVERAGE = 0.99
MAX_THICKNESS_ERROR = 50e-6
P95_THICKNESS_ERROR = 15e-6
MAX_MEAN_THICKNESS_ERROR = 5e-6


def featured_config(tmp_path: Path) -> Path:
    """The shipped session.yaml with the featured band casing and the report settings."""
    import yaml

    from casescan_bringup.session import share_dir

    config = yaml.safe_load((share_dir() / 'session.yaml').read_text())
    config['casings']['featured_band'] = dict(FEATURED_CASING)
    config['session']['report'] = dict(FEATURED_REPORT)
    path = tmp_path / 'session.yaml'
    path.write_text(yaml.safe_dump(config))
    return path


def read_ply(path: Path) -> np.ndarray:
    """Points of a binary little-endian PLY of float properties (x, y, z first), m."""
    with open(path, 'rb') as f:
        header = b''
        while not header.endswith(b'end_header\n'):
            line = f.readline()
            assert line, 'PLY header does not end'
            header += line
        lines = header.decode('ascii').split('\n')
        assert lines[1] == 'format binary_little_endian 1.0'
        count = int(next(ln for ln in lines if ln.startswith('element vertex')).split()[2])
        props = [ln.split()[2] for ln in lines if ln.startswith('property float')]
        assert props[:3] == ['x', 'y', 'z']
        data = np.frombuffer(f.read(), dtype='<f4')
    assert data.size == count * len(props)
    return data.reshape(count, len(props))[:, :3].astype(float)


def bag_plan_and_status(bag: Path) -> tuple:
    """The last scan_plan (decoded) and every sim/status of a session bag, clouds unread."""
    from rosbags.highlevel import AnyReader

    from casescan_planner.conversions import plan_from_msg

    plan, status = None, []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections
                 if c.topic.endswith(('/scan_plan', '/sim/status'))]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic.endswith('/scan_plan'):
                plan = plan_from_msg(msg)
            else:
                status.append(msg)
    return plan, status


@pytest.mark.timeout(900)
def test_featured_session_both_walls_meets_the_bars_of_independent_oracles(tmp_path):
    """A whole session of a featured casing, both walls, judged without the report's code.

    The report's own figures must agree with oracles that share no code with it
    (:mod:`support.oracles`: the design mesh sampled by trimesh, an exhaustive nearest-point
    search, radial rays through the mesh for the design thickness, medians of round patches
    for the measured one) and both must meet the quality bars.
    """
    out = tmp_path / 'session'
    code, stdout, err = finish(start_session(out, '--config', str(featured_config(tmp_path)),
                                             args=FEATURED_ARGS), 800)
    assert code == 0, err[-4000:]
    assert 'reconstruction rate outer' in stdout and 'reconstruction rate inner' in stdout
    check_featured_session(out)


def check_featured_session(out: Path) -> None:
    """Judge the session folder ``out`` of the featured session (see the test above)."""
    from support import oracles

    summary = json.loads((out / 'report' / 'summary.json').read_text())
    assert summary['parameters'] == {'spacing_m': 0.001, 'tolerance_m': 0.00175,
                                     'cell_m': 0.01}
    rec = json.loads((out / 'bag' / 'recorder_summary.json').read_text())
    bag = summary['bag']
    # Nothing lost: what the recorder received is in the bag, nothing dropped or malformed.
    assert sum(rec['dropped'].values()) == 0
    assert {t: n for t, n in rec['received'].items() if n} == \
        {t: n for t, n in bag['topic_counts'].items() if n}
    assert bag['malformed_clouds'] == 0 and not bag['recovered'], bag['malformed_reasons']
    assert bag['clouds'] == next(n for t, n in bag['topic_counts'].items()
                                 if t.endswith('/points'))
    plan, status = bag_plan_and_status(out / 'bag')
    # The simulator's point count (sim/status) equals the points the report used.
    final = [s for s in status if s.state != 0][-1]  # idle status follows the goal
    pts = read_ply(out / 'report' / 'points.ply')
    assert final.points == len(pts) == summary['points']['total'] > 1_000_000
    assert final.state == final.STATE_SUCCEEDED, final.message
    assert final.pose_index + 1 == final.pose_count == len(plan.positions)
    assert final.collisions == 0 and final.tracking_losses == 0
    casing = plan.casing
    assert len(casing.features) == 40
    assert {r.surface for r in plan.rings} == {'outer', 'inner'}
    # Every point lies on the part: within 2 mm of the wall band (the inner cone and the
    # thickest feature, radially) and of the casing's ends. A cloud in a wrong frame fails.
    r = np.hypot(pts[:, 0], pts[:, 1])
    tb, cb = math.tan(casing.cone_angle), math.cos(casing.cone_angle)
    r_in = casing.bottom_radius + pts[:, 2] * tb - casing.wall_thickness / cb
    t_max = max(f.thickness for f in casing.features)
    on_part = (r > r_in - 0.002) & (r < r_in + t_max / cb + 0.002) \
        & (pts[:, 2] > -0.002) & (pts[:, 2] < casing.height + 0.002)
    assert on_part.mean() >= 0.9999, f'{(~on_part).sum()} of {len(pts)} points off the part'
    mesh = casing.mesh()
    index = oracles.PointIndex(pts)
    samples = oracles.wall_samples(mesh, ORACLE_SAMPLES, seed=20)
    tol = FEATURED_REPORT['tolerance']
    for wall in ('outer', 'inner'):
        rate = float(oracles.covered(samples[wall], index, tol).mean())
        reported = summary['coverage'][wall]['reconstruction_rate']
        assert rate >= MIN_COVERAGE, f'{wall}: oracle coverage {rate:.4%}'
        assert reported >= MIN_COVERAGE, f'{wall}: reported coverage {reported:.4%}'
        # 4 standard errors of the oracle's sampling, plus the two methods' discretisation
        se = math.sqrt(max(rate * (1 - rate), 1e-4) / ORACLE_SAMPLES)
        assert abs(reported - rate) <= 4 * se + 0.001, (wall, reported, rate)
    patches = oracles.patch_thickness(mesh, index, casing.cone_angle, casing.height,
                                      count=500, radius=0.005, seed=21)
    assert len(patches.design) >= 150, len(patches.design)
    levels = set(np.round(patches.design, 6).tolist())
    assert {0.002, 0.004} <= levels, levels  # pocket floors and ribs both measured
    err_abs = np.abs(patches.error)
    assert err_abs.max() <= MAX_THICKNESS_ERROR, err_abs.max()
    assert np.percentile(err_abs, 95) <= P95_THICKNESS_ERROR, np.percentile(err_abs, 95)
    assert abs(float(patches.error.mean())) <= MAX_MEAN_THICKNESS_ERROR
    off = summary['thickness']['off_feature_edges']
    assert off['cells'] >= 2000, off
    assert off['max_abs_m'] <= MAX_THICKNESS_ERROR and off['p95_abs_m'] <= P95_THICKNESS_ERROR
    assert abs(off['mean_m']) <= MAX_MEAN_THICKNESS_ERROR, off
