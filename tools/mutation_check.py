#!/usr/bin/env python3
"""Mutation check of the test suite (issue 20): deliberate faults that the suite must catch.

Each mutation replaces one exact piece of source text with a faulty one, runs the tests named
for it, records whether they failed (the fault is *killed*) or passed (it *survived*), and
puts the file back byte for byte. Not part of ``make test``: run it by hand in a worktree whose
mutated files have no uncommitted changes (it refuses otherwise), after ``source setup.sh``::

    nice -n 10 python tools/mutation_check.py               # every mutation
    python tools/mutation_check.py --list                   # names and tests only
    python tools/mutation_check.py rapid_swap csv_quat      # some of them

The Python packages are symlinked into the colcon install (``--symlink-install``), so a
mutated source file is what the tests and the node executables they start run. A mutation
whose source text is no longer found is reported as ``stale`` (update its ``old`` text).
Exit code 0 when every selected mutation was killed.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Tuple

ROOT = Path(__file__).resolve().parents[1]
SRC = 'ros2_ws/src'


@dataclass(frozen=True)
class Mutation:
    """One deliberate fault.

    :ivar name: short id.
    :ivar fault: what is wrong, in words.
    :ivar path: file, relative to the repository root.
    :ivar old: exact text replaced (must occur exactly once).
    :ivar new: the faulty text.
    :ivar tests: pytest node ids (relative to the root) expected to catch it.
    """

    name: str
    fault: str
    path: str
    old: str
    new: str
    tests: Tuple[str, ...]


MUTATIONS = (
    Mutation(
        'coverage_halved', 'the report halves the reconstruction rate',
        f'{SRC}/casescan_bringup/casescan_bringup/core/coverage.py',
        'rate=float(covered.mean()) if n else 0.0',
        'rate=0.5 * float(covered.mean()) if n else 0.0',
        (f'{SRC}/casescan_bringup/test/test_core_report.py',)),
    Mutation(
        'rapid_swap', 'two RAPID robtargets swapped (poses 2 and 3)',
        f'{SRC}/casescan_planner/casescan_planner/core/export.py',
        "add(f'    CONST robtarget p{i:04d} := ' + _pose_text(pos[i], quat[i])[:-1]",
        "add(f'    CONST robtarget p{i:04d} := ' + _pose_text(pos[{2: 3, 3: 2}.get(i, i)], "
        "quat[{2: 3, 3: 2}.get(i, i)])[:-1]",
        (f'{SRC}/casescan_planner/test/test_core_export.py',)),
    Mutation(
        'csv_quat', 'CSV export writes qy in the qx column and qx in the qy column',
        f'{SRC}/casescan_planner/casescan_planner/core/export.py',
        '+ [repr(float(v)) for v in plan.quaternions[i]]',
        '+ [repr(float(v)) for v in plan.quaternions[i][[1, 0, 2, 3]]]',
        (f'{SRC}/casescan_planner/test/test_core_export.py',)),
    Mutation(
        'rapid_wxyz', 'RAPID quaternions written (x, y, z, w) instead of (w, x, y, z)',
        f'{SRC}/casescan_planner/casescan_planner/core/transforms.py',
        'return np.concatenate([u[..., 3:4], u[..., :3]], axis=-1)',
        'return u',
        (f'{SRC}/casescan_planner/test/test_core_export.py',)),
    Mutation(
        'trigger_latched', 'the scanner trigger output never drops once it rose',
        f'{SRC}/casescan_io/casescan_io/core/iomodule.py',
        "'scanner_trigger': self._state == State.ACQUIRING,",
        "'scanner_trigger': self._state == State.ACQUIRING "
        "or self._actual['scanner_trigger'],",
        (f'{SRC}/casescan_io/test/test_core_iomodule.py',)),
    Mutation(
        'modbus_first_read_beat', 'io_node counts the first Modbus read of the heartbeat bit '
        'as a heartbeat (arms with no robot heartbeat)',
        f'{SRC}/casescan_io/casescan_io/io_node.py',
        "if previous != value and not (name == 'heartbeat' and previous is None):",
        'if previous != value:',
        (f'{SRC}/casescan_io/test/test_node_io.py::'
         'test_modbus_heartbeat_arms_scans_and_a_stuck_bit_faults',)),
    Mutation(
        'watchdog_doubled', 'the heartbeat watchdog allows twice the configured gap',
        f'{SRC}/casescan_io/casescan_io/core/iomodule.py',
        'return last is not None and self._now < last + self._config.heartbeat_timeout',
        'return last is not None and self._now < last + 2 * self._config.heartbeat_timeout',
        (f'{SRC}/casescan_io/test/test_core_iomodule.py',)),
    Mutation(
        'latency_short', 'outputs switch after 0.4 x the configured switching latency',
        f'{SRC}/casescan_io/casescan_io/core/iomodule.py',
        'self._pending.append(_Pending(t + self._config.switching_latency, name,',
        'self._pending.append(_Pending(t + 0.4 * self._config.switching_latency, name,',
        (f'{SRC}/casescan_io/test/test_node_io.py::'
         'test_sim_time_switching_latency_delays_the_trigger',)),
    Mutation(
        'modbus_heartbeat_stuck', 'the Modbus heartbeat input bit reads stuck low',
        f'{SRC}/casescan_io/casescan_io/core/modbus.py',
        'return {name: bool(reply.bits[i]) for i, name in enumerate(INPUTS)}',
        "return {name: bool(reply.bits[i]) and name != 'heartbeat' "
        'for i, name in enumerate(INPUTS)}',
        (f'{SRC}/casescan_io/test/test_core_modbus.py',
         f'{SRC}/casescan_io/test/test_node_io.py::'
         'test_modbus_heartbeat_arms_scans_and_a_stuck_bit_faults')),
    Mutation(
        'recorder_drops_10th', 'the recorder silently drops every 10th point cloud',
        f'{SRC}/casescan_bringup/casescan_bringup/recorder_node.py',
        '            if topic in self.malformed:\n'
        '                self._check_cloud(topic, data)\n',
        '            if topic in self.malformed:\n'
        '                self._check_cloud(topic, data)\n'
        "                self._n10 = getattr(self, '_n10', 0) + 1\n"
        '                if self._n10 % 10 == 0:\n                    continue\n',
        (f'{SRC}/casescan_bringup/test/test_node_recorder.py',)),
    Mutation(
        'thickness_offset', 'the measured wall thickness is 20 um too thick',
        f'{SRC}/casescan_bringup/casescan_bringup/core/thickness.py',
        'measured = (medians[0] - medians[1]) * cos_b',
        'measured = (medians[0] - medians[1]) * cos_b + 20e-6',
        (f'{SRC}/casescan_bringup/test/test_core_report.py',)),
    Mutation(
        'stray_cloud_frame', 'one point cloud frame in 50 is published 2 cm off (wrong frame)',
        f'{SRC}/casescan_scanner_sim/casescan_scanner_sim/scanner_sim_node.py',
        'ser.cloud(fr.points, fr.intensity, fr.line, stamp_s))',
        'ser.cloud(fr.points + (0.02 if int(fr.sim_time * 10) % 50 == 0 else 0.0), '
        'fr.intensity, fr.line, stamp_s))',
        ('tests/test_session_system.py::'
         'test_featured_session_both_walls_meets_the_bars_of_independent_oracles',)),
    Mutation(
        'boss_loses', 'design thickness: pockets win over bosses where they overlap',
        f'{SRC}/casescan_planner/casescan_planner/core/casing.py',
        "        for kind in ('pocket', 'boss'):\n            for feat in self.features:",
        "        for kind in ('boss', 'pocket'):\n            for feat in self.features:",
        (f'{SRC}/casescan_planner/test/test_core_casing.py::'
         'test_bosses_win_over_pockets_inside_their_circle',)),
)


def run_tests(tests: Tuple[str, ...], timeout: float) -> Tuple[bool, str]:
    """Run pytest on ``tests``; return (failed, last lines of its output)."""
    cmd = [sys.executable, '-m', 'pytest', '-q', '-x', '-p', 'no:randomly', *tests]
    try:
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return True, f'timed out after {timeout} s (counted as killed: the tests did not pass)'
    lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if ln.strip()]
    failed_ids = [ln.split(' - ')[0].replace('FAILED ', '') for ln in lines
                  if ln.startswith(('FAILED ', 'ERROR ')) and '::' in ln]
    first_error = [ln[1:].strip()[:160] for ln in lines if ln.startswith('E ')][:1]
    summary = lines[-1] if lines else ''
    return proc.returncode != 0, '; '.join(failed_ids[:3] + first_error + [summary])


def git_clean(path: Path) -> bool:
    """Return True when ``path`` has no uncommitted changes."""
    out = subprocess.run(['git', 'status', '--porcelain', '--', str(path)], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    return out.strip() == ''


def apply_and_run(m: Mutation, timeout: float) -> Tuple[str, str, float]:
    """Apply ``m``, run its tests, restore the file; return (verdict, detail, seconds)."""
    path = ROOT / m.path
    original = path.read_bytes()
    text = original.decode('utf-8')
    if text.count(m.old) != 1:
        return 'stale', f'source text found {text.count(m.old)} times in {m.path}', 0.0
    t0 = time.monotonic()
    try:
        path.write_text(text.replace(m.old, m.new), encoding='utf-8')
        failed, detail = run_tests(m.tests, timeout)
    finally:
        path.write_bytes(original)
    return ('killed' if failed else 'SURVIVED'), detail, time.monotonic() - t0


def main(argv=None) -> int:  # type: ignore[no-untyped-def]
    """Run the selected mutations and print the table."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('names', nargs='*', help='mutations to run (default: all)')
    p.add_argument('--list', action='store_true', help='list the mutations and exit')
    p.add_argument('--timeout', type=float, default=900.0, help='per mutation, s')
    args = p.parse_args(argv)
    known = {m.name: m for m in MUTATIONS}
    unknown = [n for n in args.names if n not in known]
    if unknown:
        p.error(f'unknown mutations {unknown}; known: {", ".join(known)}')
    chosen = [known[n] for n in args.names] if args.names else list(MUTATIONS)
    if args.list:
        for m in chosen:
            print(f'{m.name}: {m.fault}\n    {m.path}\n    tests: {" ".join(m.tests)}')
        return 0
    dirty = sorted({m.path for m in chosen if not git_clean(ROOT / m.path)})
    if dirty:
        print(f'refusing: uncommitted changes in {dirty} (commit or stash them first)',
              file=sys.stderr)
        return 2
    rows = []
    for m in chosen:
        verdict, detail, secs = apply_and_run(m, args.timeout)
        rows.append((m, verdict, detail, secs))
        print(f'{verdict:8s} {m.name} ({secs:.0f} s): {detail}', flush=True)
    print('\n| mutation | fault | verdict | caught by |\n|---|---|---|---|')
    for m, verdict, detail, _ in rows:
        print(f'| {m.name} | {m.fault} | {verdict} | {detail} |')
    return 0 if all(v == 'killed' for _, v, _, _ in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
