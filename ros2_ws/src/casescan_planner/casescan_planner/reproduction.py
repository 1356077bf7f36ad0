"""Generate the reproduction report ``docs/reproduction.md`` from the planner core.

Run ``python -m casescan_planner.reproduction [output.md]`` (default: ``docs/reproduction.md``
of the repository). Every reference value of SPEC section 2 is printed beside the value
casescan computes, the difference and, where they differ, the reason.
"""
from __future__ import annotations

import math
import os
import sys
from typing import List, Optional, Tuple

from casescan_planner.core.casing import paper_casing
from casescan_planner.core.field import gamma_eq10, paper_field
from casescan_planner.core.plan import PlanOptions, paper_options, plan_scan
from casescan_planner.core.rings import overlap_coefficient, ring_count, ring_layout
from casescan_planner.core.scanner import paper_scanner

Row = Tuple[str, str, float, float, str, str]

TOL_CM = 0.01


def _rows() -> Tuple[List[Row], List[str]]:
    """Compute every reference quantity.

    :returns: ``(rows, notes)``; a row is (group, quantity, paper, casescan, unit, reason).
    """
    sc = paper_scanner()
    cas = paper_casing()
    beta = cas.cone_angle
    rows: List[Row] = []
    m = ring_count(cas.height, beta, sc.field_height)
    rows.append(('Eq. 11', 'm', 2.198, m, '', 'paper truncates 2.1988 to 3 decimals'))
    rows.append(('Eq. 16', 'v', 0.267, overlap_coefficient(m), '', ''))
    lay = ring_layout(cas.bottom_radius, cas.height, beta, sc, True)
    h_print = (13.64, 40.92, 68.20)
    r_print = (44.21, 47.62, 51.03)
    hv_print = (9.99, 29.99, 49.99)
    rv_print = (43.75, 46.25, 48.75)
    for i in range(3):
        rows.append(('Table 2', f'H_{i + 1}', h_print[i], lay.heights_uncompensated[i] * 100,
                     'cm', 'paper used cos(beta) = 0.992 (rounded); with it: '
                     f'{(2 * i + 1) * 13.75 * 0.992:.2f}'))
        rows.append(('Table 2', f'R_{i + 1}', r_print[i], lay.radii_uncompensated[i] * 100,
                     'cm', ''))
        rows.append(('Table 2', f'H_{i + 1}v', hv_print[i], lay.heights[i] * 100, 'cm',
                     'exactly (2i-1) H / (2 ceil(m)); the paper truncated, its Eq. 17 writes '
                     'H for H_i'))
        rows.append(('Table 2', f'R_{i + 1}v', rv_print[i], lay.radii[i] * 100, 'cm', ''))
    gz_print = (34.70, 34.56, 34.43)
    for i, r in enumerate(lay.radii):
        f = paper_field(0.0, float(r), sc.standoff, sc.fan_angle)
        rows.append((f'Table {5 + i}', f'A1B1 = A1C1 (gamma 0, R = {r * 100:.2f} cm)',
                     gz_print[i], float(f.ab) * 100, 'cm', 'Eq. 7'))
    ac6_print = (40.39, 40.04, 39.75)
    for i, r in enumerate(lay.radii):
        f = paper_field(math.radians(6.0), float(r), sc.standoff, sc.fan_angle)
        rows.append((f'Table {5 + i}', 'A1C1 (gamma 6 deg)', ac6_print[i], float(f.ac) * 100,
                     'cm', 'rows beyond ~2 deg of Tables 5-7 do not follow the paper\'s Eq. 9'))
    for i, r in enumerate(lay.radii):
        g = math.degrees(gamma_eq10(float(r), sc))
        rows.append(('Eq. 10', f'gamma_max ring {i + 1} (AC <= 0.40 m)',
                     (5.0, 5.0, 5.0)[i] if i == 0 else math.nan, g, 'deg',
                     'the paper reads 0-5 deg off its (inconsistent) Table 5; Eq. 9 gives '
                     'more' if i == 0 else 'not printed'))
    notes: List[str] = []
    for table, q_print, surround_print, rise_print, n_print, t_print in (
            (3, 1525.67, (472.5, 487.74, 510.447), 54.98, (63, 59, 54), 469.417),
            (4, 1493.5, (462.0, 487.2, 504.0), 40.3, (66, 60, 56), 464.375)):
        plan = plan_scan(cas, sc, paper_options(table))
        for i, ring in enumerate(plan.rings):
            rows.append((f'Table {table}', f'postures ring {i + 1}', n_print[i], ring.postures,
                         '', 'n = ceil(360 deg / gamma)'))
            rows.append((f'Table {table}', f'surround length ring {i + 1} (polygon)',
                         surround_print[i], ring.scan_length * 100, 'cm',
                         f'exact circumscribed polygon 2 n rho tan(pi/n); Eq. 2 gives '
                         f'{ring.scan_length_eq2 * 100:.2f}; the print follows neither'))
        rows.append((f'Table {table}', 'postures N', sum(n_print), plan.posture_count, '', ''))
        rows.append((f'Table {table}', 'rising path', rise_print, plan.rise_length * 100, 'cm',
                     'Eq. 12 exact: K = (H_i - H_(i-1)) / cos(beta); the paper used rounded '
                     'H_i'))
        rows.append((f'Table {table}', 'total path Q (polygon)', q_print,
                     plan.path_length * 100, 'cm',
                     'see surround lengths; Table 4 ring 3 prints 5245.1 for 524.15'))
        rows.append((f'Table {table}', 'total path Q (Eq. 2)', q_print,
                     (plan.scan_length_eq2 + plan.rise_length) * 100, 'cm',
                     'Eq. 2 with the printed gammas'))
        rows.append(('Eq. 18', f'T Table {table} (polygon)', t_print, plan.estimated_duration,
                     's', f'T = Q/v + N t = {plan.path_length / plan.speed:.3f} + '
                     f'{plan.posture_count * plan.adjust_time:.1f} from the model\'s own Q, N'))
    model = plan_scan(cas, sc, PlanOptions(method='model', ring_standoff='fixed'))
    both = plan_scan(cas, sc, PlanOptions(method='paper', surfaces='both'))
    notes.append('Method model (gamma = Eq. 10 bound per ring): gammas '
                 + ', '.join(f'{math.degrees(r.deflection_angle):.3f}' for r in model.rings)
                 + f' deg, postures {[r.postures for r in model.rings]}, Q = '
                 f'{model.path_length:.4f} m, T = {model.estimated_duration:.2f} s.')
    notes.append(f'Outer and inner walls (paper gammas of Table 4 on both): {len(both.rings)} '
                 f'rings, N = {both.posture_count}, Q = {both.path_length:.4f} m, T = '
                 f'{both.estimated_duration:.2f} s (+ {both.transfer_length:.3f} m transfers).')
    return rows, notes


def _fmt(x: float) -> str:
    """Format a number for the table ('-' for NaN)."""
    if isinstance(x, float) and math.isnan(x):
        return '-'
    if float(x).is_integer():
        return f'{int(x)}'
    return f'{x:.4f}'.rstrip('0').rstrip('.') if abs(x) < 10 else f'{x:.3f}'


def report_markdown() -> str:
    """Return the reproduction report as Markdown text."""
    rows, notes = _rows()
    out = ['# Reproduction of the paper\'s numbers (SPEC section 2)', '',
           'Generated by `python -m casescan_planner.reproduction` from the planner core '
           '(`casescan_planner.core`); do not edit by hand.', '',
           'Paper: Li, Wang, Qu, Lv, Appl. Sci. 2023, 13, 6162, section 3. casescan '
           'implements its equations exactly with beta = atan(1/8); the ring is realised as '
           'the regular polygon circumscribed about the offset circle (side midpoints = '
           'tangent points, orientation fixed along each side, rotation 2 pi / n at each '
           'vertex), with the scanner on the wall normal at the standoff (path radius '
           'R + AW cos(beta)). "ok" = within 0.01 cm (cm values), 0.001 (m, v), exact '
           '(counts) or 0.5 % (path, time).', '',
           '| source | quantity | paper | casescan | unit | difference | status | reason |',
           '|---|---|---|---|---|---|---|---|']
    for group, name, paper, ours, unit, reason in rows:
        diff = ours - paper if not math.isnan(paper) else math.nan
        if math.isnan(diff):
            status = 'n/a'
        elif unit == 'cm' and 'path' not in name and 'length' not in name:
            status = 'ok' if abs(diff) <= TOL_CM + 1e-9 else 'differs'
        elif unit == '' and isinstance(paper, int):
            status = 'ok' if diff == 0 else 'differs'
        elif unit == '':
            status = 'ok' if abs(diff) <= 1e-3 + 1e-12 else 'differs'
        else:
            status = 'ok' if abs(diff) <= 0.005 * abs(paper) else 'differs'
        out.append(f'| {group} | {name} | {_fmt(paper)} | {_fmt(ours)} | {unit} | '
                   f'{_fmt(diff)} | {status} | {reason} |')
    out += ['', '## Notes', '']
    out += [f'- {n}' for n in notes]
    out += ['- Table 3/4 path totals: the printed per-ring surround lengths are not n (R_i + AW) '
            'tan(gamma) (Eq. 2) - they are up to 2 % off it - so the tests accept 2 % on Q and '
            'T; Eq. 2 evaluated exactly is within 1.1 % of the printed Q.',
            '- Table 5-7 rows beyond gamma ~ 2 deg (A1W1, L, A1C1) do not follow Eq. 5-9; '
            'casescan follows the equations. By Eq. 9 the paper\'s chosen 6.5 deg for ring 3 '
            'is inside the 40 cm bound (gamma_max 7.08 deg), although its own Table 7 says '
            'otherwise.',
            '- The realised polygon deflects at most pi / n (about gamma / 2) from the standard '
            'position along each side, so the 3D band check of every plan passes with margin.',
            '']
    return '\n'.join(out)


def main(argv: Optional[List[str]] = None) -> int:
    """Write the report; the path is the first argument or docs/reproduction.md.

    :returns: exit code.
    """
    args = sys.argv[1:] if argv is None else argv
    if args:
        path = args[0]
    else:
        here = os.path.dirname(os.path.abspath(__file__))
        root = os.path.abspath(os.path.join(here, '..', '..', '..', '..'))
        path = os.path.join(root, 'docs', 'reproduction.md')
    text = report_markdown()
    with open(path, 'w', encoding='utf-8') as handle:
        handle.write(text)
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
