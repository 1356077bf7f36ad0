"""Watertight triangle mesh of a cone casing (:class:`ConeCasing`) true to its design.

Construction (structured, conforming), in the cylindrical parameters ``(theta, z)`` of the
workpiece frame:

* **Columns.** The wall is cut into strips between *columns*: lines of constant azimuth,
  i.e. generatrices of the cone. The columns are the pocket side edges, the extreme
  azimuths of every boss outline, the azimuths where a boss outline crosses a pocket's
  axial edge or a rim, one column per angular step of each boss outline (so the outline
  polygon stays within the chord tolerance of the circle) and, between those, evenly spread
  columns at most ``spacing`` apart along the top (widest) circumference.
* **Cuts.** Every strip is cut by the outline pieces that cross it: pocket axial edges
  (constant ``z``), boss outline chords (between the outline's points on the strip's two
  columns) and rows of constant ``z`` about ``spacing`` apart (a row is left out of a strip
  where it would cross a boss chord). Where two outline chords would cross inside a strip,
  a column is added at the crossing. Cuts never cross, so each strip is a stack of regions,
  each bounded by two cuts and the two columns.
* **Levels.** Each region takes the design wall thickness
  (:meth:`ConeCasing.design_thickness`) at its centre, so the mesh uses the design's own
  feature definition; it is lifted to the radius ``inner_radius(z) + thickness / cos(beta)``
  of that level. The inner wall is the level of thickness 0 on the same columns.
* **Walls.** The design's thickness jumps at an outline, so the true surface has a step
  there: wherever two neighbouring regions have different levels, a side wall joins them
  along their common edge (at constant ``(theta, z)``, i.e. radial); the rims are the walls
  between the inner wall and the outer regions along ``z = 0`` and ``z = H``. A parameter
  vertex has one mesh vertex per level that touches it, and a wall passes through every
  intermediate level present at its end vertices, so three levels meeting at a point (a
  boss crossing a pocket edge) stay watertight.

Why this and not a Delaunay triangulation of the ``(arc, z)`` domain: a strip between two
generatrices of a cone is planar, so every outer and inner face lies exactly in the plane of
its strip and both walls have the *same* chord error (sagitta ``w**2 / (8 r)`` for a strip
of width ``w``, at most ``spacing**2 / (8 r)``); it cancels in the wall thickness (outer minus
inner radius) instead of adding a pattern of its own, which a Delaunay mesh of the outer wall
over a ruled inner wall would. The outlines are exact by construction (no Gabriel-edge
conditions to meet, no cocircular grid points), pocket edges need no dense sampling, and the
face count grows with the number of columns times rows, as the height-field mesh did.

All lengths in m, angles in rad, workpiece frame (origin at the bottom centre, z up the axis).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, List, Sequence, Tuple

import numpy as np
import trimesh

from casescan_planner.core.casing import _wrap
from casescan_planner.errors import CasingError

#: z values on one column closer than this are one mesh vertex, m (far above the float32
#: resolution of mesh files, so a written and re-read mesh keeps its vertices apart).
MERGE_TOL = 1e-6
#: Columns closer than this are one column (the outline's own columns win over the
#: sampled ones of a boss outline), rad (about 1 um at a 0.5 m radius).
COLUMN_TOL = 2e-6
#: Passes that add columns at outline crossings before giving up.
MAX_PASSES = 12
#: Largest number of rows a narrow strip skips (see :func:`_layout`).
MAX_ROW_SKIP = 8
#: Fewest columns per boss outline (half circle).
MIN_BOSS_COLUMNS = 8


@dataclass(frozen=True)
class _Pocket:
    """Pocket outline: side edges at ``theta +/- half``, axial edges at ``z0`` and ``z1``."""

    theta: float
    half: float
    z0: float
    z1: float


@dataclass(frozen=True)
class _Boss:
    """Boss outline: ``(u r_nom(z))**2 + (z - z_c)**2 = R**2`` with ``u = theta - theta_c``.

    ``r_nom(z) = a0 + tan_b z`` is the nominal outer radius, the radius at which
    :meth:`ConeCasing.design_thickness` measures a boss's arc.
    """

    theta: float
    z: float
    radius: float
    a0: float
    tan_b: float

    @property
    def r_centre(self) -> float:
        """Nominal outer radius at the boss centre, m."""
        return self.a0 + self.tan_b * self.z

    @property
    def u_max(self) -> float:
        """Largest azimuth offset of the outline from the centre, rad."""
        return self.radius / math.sqrt(self.r_centre ** 2 - (self.radius * self.tan_b) ** 2)

    def z_at(self, u: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Lower and upper outline heights on the column at azimuth offset ``u``.

        :param u: azimuth offsets from the centre, rad, ``|u| <= u_max``.
        :returns: ``(z_lo, z_hi)``, m; equal at the extreme columns.
        """
        u = np.asarray(u, dtype=float)
        alpha = u * self.tan_b
        p = u * self.r_centre
        a = 1.0 + alpha * alpha
        disc = np.maximum(self.radius ** 2 * a - p * p, 0.0)
        half = np.sqrt(disc) / a
        half = np.where(half < MERGE_TOL, 0.0, half)
        mid = self.z - alpha * p / a
        return mid - half, mid + half

    def residual(self, theta: float, z: float) -> Tuple[float, float, float]:
        """Outline equation ``(u r_nom(z))**2 + (z - z_c)**2 - R**2`` and its gradient.

        :param theta: azimuth, rad.
        :param z: height, m.
        :returns: value (m^2), derivative by theta (m^2/rad) and by z (m).
        """
        u = float(_wrap(theta - self.theta))
        a = self.a0 + self.tan_b * z
        dz = z - self.z
        return ((u * a) ** 2 + dz * dz - self.radius ** 2, 2.0 * u * a * a,
                2.0 * u * u * a * self.tan_b + 2.0 * dz)

    def u_at_z(self, z: float) -> float:
        """Azimuth offset (>= 0) where the outline crosses height ``z``; NaN if it does not.

        :param z: height, m.
        :returns: rad.
        """
        dz = z - self.z
        if abs(dz) >= self.radius:
            return float('nan')
        return math.sqrt(self.radius ** 2 - dz * dz) / (self.a0 + self.tan_b * z)


def _outlines(casing: Any) -> Tuple[List[_Pocket], List[_Boss]]:
    """Feature outlines of a casing, from the fields that ``design_thickness`` uses.

    :param casing: the :class:`ConeCasing`.
    :returns: pockets and bosses.
    :raises CasingError: for a boss wider than half the circumference.
    """
    tan_b = math.tan(casing.cone_angle)
    pockets: List[_Pocket] = []
    bosses: List[_Boss] = []
    for f in casing.features:
        if f.kind == 'pocket':
            r_c = casing.bottom_radius + f.z_center * tan_b
            pockets.append(_Pocket(theta=float(f.theta_center), half=0.5 * f.width / r_c,
                                   z0=f.z_center - 0.5 * f.height,
                                   z1=f.z_center + 0.5 * f.height))
        elif f.kind == 'boss':
            b = _Boss(theta=float(f.theta_center), z=float(f.z_center), radius=0.5 * f.width,
                      a0=float(casing.bottom_radius), tan_b=tan_b)
            if b.radius >= 0.5 * b.r_centre or b.u_max >= 0.5 * math.pi:
                raise CasingError(f'boss of diameter {f.width} m at z = {f.z_center} m is too '
                                  'large to mesh (it must span less than half the '
                                  'circumference)')
            bosses.append(b)
    return pockets, bosses


def _fill(required: np.ndarray, start: float, period: float, step: float,
          closed: bool) -> np.ndarray:
    """Sorted required values with evenly spread values added so no gap exceeds ``step``.

    :param required: values, sorted and unique.
    :param start: first value when ``required`` is empty.
    :param period: length of the (periodic) domain, or of the interval.
    :param step: largest gap.
    :param closed: periodic (columns) or an interval whose ends are in ``required`` (rows).
    :returns: sorted values.
    """
    if required.size == 0:
        n = max(1, int(math.ceil(period / step)))
        return start + period * np.arange(n) / n
    ends = np.r_[required[1:], required[0] + period] if closed else required[1:]
    out = []
    for a, b in zip(required[:len(ends)], ends):
        m = max(1, int(math.ceil((b - a) / step - 1e-9)))
        out.append(a + (b - a) * np.arange(m) / m)
    if not closed:
        out.append(required[-1:])
    return np.concatenate(out)


def _columns(pockets: Sequence[_Pocket], bosses: Sequence[_Boss], hlines: np.ndarray,
             step: float, chord_tol: float, extra: Sequence[float]) -> np.ndarray:
    """Azimuths of the columns in ``[-pi, pi)``, sorted.

    :param pockets: pocket outlines.
    :param bosses: boss outlines.
    :param hlines: heights of the horizontal outline lines (pocket axial edges, rims), m.
    :param step: largest angular gap between columns, rad.
    :param chord_tol: largest sagitta of a boss outline chord, m.
    :param extra: azimuths added at outline crossings, rad.
    :returns: column azimuths, rad.
    """
    exact: List[float] = list(extra)
    sampled: List[float] = []
    for p in pockets:
        if p.half < math.pi:
            exact += [p.theta - p.half, p.theta + p.half]
    for b in bosses:
        exact += [b.theta - b.u_max, b.theta + b.u_max]
        for z in hlines:
            u = b.u_at_z(float(z))
            if math.isfinite(u) and u > 0.0:
                exact += [b.theta - u, b.theta + u]
        dphi = min(math.pi / MIN_BOSS_COLUMNS, math.sqrt(8.0 * chord_tol / b.radius))
        n = int(math.ceil(math.pi / dphi))
        phi = math.pi * np.arange(1, n) / n
        sampled += list(b.theta + b.radius * np.cos(phi) / b.r_centre)
    ex = np.unique(_wrap(np.asarray(exact, dtype=float))) if exact else np.zeros(0)
    if ex.size > 1:
        ex = ex[np.r_[True, np.diff(ex) > COLUMN_TOL]]
    sa = _wrap(np.asarray(sampled, dtype=float)) if sampled else np.zeros(0)
    if ex.size and sa.size:
        pos = np.searchsorted(ex, sa)
        d_lo = np.abs(_wrap(sa - ex[(pos - 1) % ex.size]))
        d_hi = np.abs(_wrap(ex[pos % ex.size] - sa))
        sa = sa[np.minimum(d_lo, d_hi) > COLUMN_TOL]
    req = np.unique(np.concatenate([ex, sa]))
    if req.size > 1:
        req = req[np.r_[True, np.diff(req) > COLUMN_TOL]]
    cols = _fill(req, -math.pi, 2.0 * math.pi, step, closed=True)
    return np.sort(_wrap(cols))


@dataclass
class _Layout:
    """Strips, cuts and parameter vertices of one column set.

    :ivar cols: ``(n,)`` column azimuths, rad.
    :ivar vcol: ``(V,)`` column of each parameter vertex (vertices sorted by column, z).
    :ivar vz: ``(V,)`` height of each parameter vertex, m.
    :ivar vstart: ``(n + 1,)`` first vertex of each column.
    :ivar cuts: per strip, ``(m, 2)`` local vertex indices (left, right) of its cuts,
        sorted bottom to top; the first is the bottom rim, the last the top rim.
    """

    cols: np.ndarray
    vcol: np.ndarray
    vz: np.ndarray
    vstart: np.ndarray
    cuts: List[np.ndarray]


def _boss_crossing(a: _Boss, b: _Boss, theta: float, z: float) -> float:
    """Azimuth where two boss outlines cross, by Newton's method from a nearby point.

    :param a: first outline.
    :param b: second outline.
    :param theta: starting azimuth (where two of their chords cross), rad.
    :param z: starting height, m.
    :returns: azimuth of the crossing, rad (the start if the iteration fails).
    """
    th, zz = theta, z
    for _ in range(20):
        fa, ga_t, ga_z = a.residual(th, zz)
        fb, gb_t, gb_z = b.residual(th, zz)
        det = ga_t * gb_z - ga_z * gb_t
        if det == 0.0:
            return theta
        d_t = (fa * gb_z - ga_z * fb) / det
        d_z = (ga_t * fb - fa * gb_t) / det
        th, zz = th - d_t, zz - d_z
        if abs(d_t) < 1e-14 and abs(d_z) < 1e-14:
            break
    return th if abs(_wrap(th - theta)) < 0.1 else theta


def _layout(casing: Any, cols: np.ndarray, pockets: Sequence[_Pocket],
            bosses: Sequence[_Boss], rows: np.ndarray) -> Tuple[_Layout, List[float]]:
    """Cut the strips between the columns; report outline crossings inside strips.

    :param casing: the casing (height).
    :param cols: column azimuths, rad.
    :param pockets: pocket outlines.
    :param bosses: boss outlines.
    :param rows: heights of the rows, m, including 0 and H.
    :returns: the layout and the azimuths of crossings (empty when there are none).
    """
    height = float(casing.height)
    n = cols.size
    th0 = cols
    th1 = np.r_[cols[1:], cols[0] + 2.0 * math.pi]
    mid = 0.5 * (th0 + th1)
    # feature cuts: strip, z left, z right
    fk: List[np.ndarray] = []
    fl: List[np.ndarray] = []
    fr: List[np.ndarray] = []
    fb: List[np.ndarray] = []   # boss of a chord, -1 for other cuts
    for p in pockets:
        if p.half < math.pi:
            ks = np.flatnonzero(np.abs(_wrap(mid - p.theta)) < p.half)
        else:
            ks = np.arange(n)
        for z in (p.z0, p.z1):
            if 0.0 < z < height and ks.size:
                fk.append(ks)
                fl.append(np.full(ks.size, z))
                fr.append(np.full(ks.size, z))
                fb.append(np.full(ks.size, -1))
    for ib, b in enumerate(bosses):
        ks = np.flatnonzero(np.abs(_wrap(mid - b.theta)) < b.u_max)
        if not ks.size:
            continue
        lo0, hi0 = b.z_at(np.clip(_wrap(th0[ks] - b.theta), -b.u_max, b.u_max))
        lo1, hi1 = b.z_at(np.clip(_wrap(th1[ks] - b.theta), -b.u_max, b.u_max))
        for zl, zr in ((lo0, lo1), (hi0, hi1)):
            keep = ~(((zl <= MERGE_TOL) & (zr <= MERGE_TOL))
                     | ((zl >= height - MERGE_TOL) & (zr >= height - MERGE_TOL)))
            fk.append(ks[keep])
            fl.append(np.clip(zl[keep], 0.0, height))
            fr.append(np.clip(zr[keep], 0.0, height))
            fb.append(np.full(int(keep.sum()), ib))
    f_k = np.concatenate(fk) if fk else np.zeros(0, dtype=np.int64)
    f_l = np.concatenate(fl) if fl else np.zeros(0)
    f_r = np.concatenate(fr) if fr else np.zeros(0)
    f_b = np.concatenate(fb) if fb else np.zeros(0, dtype=np.int64)
    # rows: every strip, except where a slanted cut spans the row; a strip narrower than
    # the row gap keeps every m-th row (m = row gap / width, at most MAX_ROW_SKIP), so its
    # faces stay about as large as the others
    inner_rows = rows[1:-1]
    gap = height / max(rows.size - 1, 1)
    width = (th1 - th0) * float(casing.outer_radius(height))
    skip = np.clip(np.floor(gap / np.maximum(width, 1e-12)), 1, MAX_ROW_SKIP).astype(np.int64)
    keep_rows = (np.arange(1, inner_rows.size + 1)[None, :] % skip[:, None]) == 0
    slanted = np.flatnonzero(np.abs(f_l - f_r) > MERGE_TOL)
    if slanted.size and inner_rows.size:
        lo = np.minimum(f_l[slanted], f_r[slanted])[:, None] + MERGE_TOL
        hi = np.maximum(f_l[slanted], f_r[slanted])[:, None] - MERGE_TOL
        spans = (inner_rows[None, :] > lo) & (inner_rows[None, :] < hi)
        for k, s in zip(f_k[slanted], spans):
            keep_rows[k] &= ~s
    rk, rj = np.nonzero(keep_rows)
    c_k = np.concatenate([np.arange(n), np.arange(n), f_k, rk]).astype(np.int64)
    c_l = np.concatenate([np.zeros(n), np.full(n, height), f_l, inner_rows[rj]])
    c_r = np.concatenate([np.zeros(n), np.full(n, height), f_r, inner_rows[rj]])
    c_b = np.concatenate([np.full(2 * n, -1), f_b, np.full(rk.size, -1)]).astype(np.int64)
    # parameter vertices: the cut ends on every column, merged within MERGE_TOL
    e_col = np.concatenate([c_k, (c_k + 1) % n])
    e_z = np.concatenate([c_l, c_r])
    order = np.lexsort((e_z, e_col))
    sc, sz = e_col[order], e_z[order]
    new = np.r_[True, (sc[1:] != sc[:-1]) | (np.diff(sz) > MERGE_TOL)]
    gid_sorted = np.cumsum(new) - 1
    gid = np.empty_like(gid_sorted)
    gid[order] = gid_sorted
    vcol = sc[new]
    vz = sz[new]
    vstart = np.searchsorted(vcol, np.arange(n + 1))
    m = c_k.size
    li = gid[:m] - vstart[c_k]
    ri = gid[m:] - vstart[(c_k + 1) % n]
    # per strip: sorted unique cuts, check for crossings
    order = np.lexsort((ri, li, c_k))
    c_k, li, ri = c_k[order], li[order], ri[order]
    c_l, c_r, c_b = c_l[order], c_r[order], c_b[order]
    dup = np.r_[False, (c_k[1:] == c_k[:-1]) & (li[1:] == li[:-1]) & (ri[1:] == ri[:-1])]
    c_k, li, ri = c_k[~dup], li[~dup], ri[~dup]
    c_l, c_r, c_b = c_l[~dup], c_r[~dup], c_b[~dup]
    cross = np.flatnonzero((c_k[1:] == c_k[:-1]) & (ri[1:] < ri[:-1]))
    crossings: List[float] = []
    for a in cross:
        b = a + 1
        k = int(c_k[a])
        da = c_r[a] - c_l[a]
        db = c_r[b] - c_l[b]
        s = (c_l[b] - c_l[a]) / (da - db) if da != db else 0.5
        s = min(max(float(s), 0.0), 1.0)
        if not 1e-6 < s < 1.0 - 1e-6:  # crossing at a column: split the strip instead
            crossings.append(float(mid[k]))
            continue
        theta = float(th0[k] + s * (th1[k] - th0[k]))
        if c_b[a] >= 0 and c_b[b] >= 0 and c_b[a] != c_b[b]:
            theta = _boss_crossing(bosses[c_b[a]], bosses[c_b[b]], theta,
                                   float(c_l[a] + s * da))
        crossings.append(theta)
    bounds = np.searchsorted(c_k, np.arange(n + 1))
    cuts = [np.column_stack([li[bounds[k]:bounds[k + 1]], ri[bounds[k]:bounds[k + 1]]])
            for k in range(n)]
    return _Layout(cols=cols, vcol=vcol, vz=vz, vstart=vstart, cuts=cuts), crossings


def _zip_many(ids_a: np.ndarray, off_a: np.ndarray, prog_a: np.ndarray, ids_b: np.ndarray,
              off_b: np.ndarray, prog_b: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Triangulate many bands between two vertex chains each (vectorised zipper).

    Band ``q`` lies between chain A ``ids_a[off_a[q]:off_a[q + 1]]`` and chain B
    ``ids_b[off_b[q]:off_b[q + 1]]``, both running the same way; the zipper advances on the
    chain whose next vertex has the smaller progress (0 at the first vertex, 1 at the last).
    A band with chains of ``n_a`` and ``n_b`` vertices gives ``n_a + n_b - 2`` triangles.

    :param ids_a: vertex ids of all A chains, concatenated.
    :param off_a: ``(Q + 1,)`` offsets of the A chains.
    :param prog_a: progress of every A vertex.
    :param ids_b: vertex ids of all B chains.
    :param off_b: ``(Q + 1,)`` offsets of the B chains.
    :param prog_b: progress of every B vertex.
    :returns: ``(T, 3)`` triangles (orientation arbitrary) and ``(T,)`` band of each.
    """
    q_a = np.repeat(np.arange(off_a.size - 1), np.diff(off_a))
    q_b = np.repeat(np.arange(off_b.size - 1), np.diff(off_b))
    ev_a = np.flatnonzero(np.r_[False, q_a[1:] == q_a[:-1]]) if q_a.size else q_a
    ev_b = np.flatnonzero(np.r_[False, q_b[1:] == q_b[:-1]]) if q_b.size else q_b
    band = np.r_[q_a[ev_a], q_b[ev_b]]
    prog = np.r_[prog_a[ev_a], prog_b[ev_b]]
    is_a = np.r_[np.ones(ev_a.size, dtype=bool), np.zeros(ev_b.size, dtype=bool)]
    pos = np.r_[ev_a, ev_b]
    order = np.lexsort((~is_a, prog, band))
    band, is_a, pos = band[order], is_a[order], pos[order]
    first = np.searchsorted(band, np.arange(off_a.size - 1))
    cum_a = np.cumsum(is_a) - is_a
    cum_b = np.cumsum(~is_a) - ~is_a
    i = cum_a - cum_a[first[band]]      # A vertices passed before this event
    j = cum_b - cum_b[first[band]]
    a_cur = ids_a[off_a[band] + i]
    b_cur = ids_b[off_b[band] + j]
    nxt = np.where(is_a, ids_a[np.minimum(off_a[band] + i + 1, ids_a.size - 1)],
                   ids_b[np.minimum(off_b[band] + j + 1, ids_b.size - 1)])
    return np.column_stack([a_cur, nxt, b_cur]), band


def cone_mesh(casing: Any, spacing: float) -> trimesh.Trimesh:
    """Build the closed wall solid of a cone casing with its features (see the module doc).

    :param casing: the :class:`~casescan_planner.core.casing.ConeCasing`.
    :param spacing: largest column gap along the top circumference and row gap along z, m;
        the flat faces deviate from the curved wall by at most ``spacing**2 / (8 r)`` and the
        boss outlines from their circles by at most ``spacing**2 / (8 r_top)``.
    :returns: watertight mesh, normals out of the material, workpiece frame, m.
    :raises CasingError: for a feature layout that cannot be meshed as a closed manifold
        solid (e.g. features touching only at a corner) or a boss too large to mesh.
    """
    height = float(casing.height)
    cos_b = math.cos(casing.cone_angle)
    r_top = float(casing.outer_radius(height))
    chord_tol = spacing * spacing / (8.0 * r_top)
    step = min(spacing / r_top, 2.0 * math.pi / 24.0)
    pockets, bosses = _outlines(casing)
    h_req = [0.0, height] + [z for p in pockets for z in (p.z0, p.z1) if 0.0 < z < height]
    hlines = np.unique(np.asarray(h_req))
    rows = _fill(hlines, 0.0, height, spacing, closed=False)
    extra: List[float] = []
    for _ in range(MAX_PASSES):
        cols = _columns(pockets, bosses, hlines, step, chord_tol, extra)
        lay, crossings = _layout(casing, cols, pockets, bosses, rows)
        if not crossings:
            break
        extra += crossings
    else:
        raise CasingError('feature outlines keep crossing inside mesh strips after '
                          f'{MAX_PASSES} refinements; use a smaller mesh spacing or move the '
                          'overlapping features apart')
    return _assemble(casing, lay, cos_b)


def _assemble(casing: Any, lay: _Layout, cos_b: float) -> trimesh.Trimesh:
    """Lift the regions to their levels, add side walls, rims and the inner wall.

    :param casing: the casing.
    :param lay: strips and cuts.
    :param cos_b: cosine of the cone half-angle.
    :returns: the checked mesh.
    :raises CasingError: if the result is not a closed, consistently oriented solid.
    """
    cols, vz, vstart, cuts = lay.cols, lay.vz, lay.vstart, lay.cuts
    n = cols.size
    th_next = np.r_[cols[1:], cols[0] + 2.0 * math.pi]
    th_s = 0.5 * (cols + th_next)
    # regions: strip, left chain g_l0..g_l1 on column k, right chain g_r0..g_r1 on k + 1
    reg_k = np.concatenate([np.full(len(c) - 1, k) for k, c in enumerate(cuts)])
    kn = (reg_k + 1) % n
    g_l0 = vstart[reg_k] + np.concatenate([c[:-1, 0] for c in cuts])
    g_l1 = vstart[reg_k] + np.concatenate([c[1:, 0] for c in cuts])
    g_r0 = vstart[kn] + np.concatenate([c[:-1, 1] for c in cuts])
    g_r1 = vstart[kn] + np.concatenate([c[1:, 1] for c in cuts])
    last = np.r_[reg_k[1:] != reg_k[:-1], True]     # top region of its strip
    first = np.r_[True, reg_k[1:] != reg_k[:-1]]    # bottom region
    z_mid = 0.25 * (vz[g_l0] + vz[g_l1] + vz[g_r0] + vz[g_r1])
    t_reg = np.asarray(casing.design_thickness(_wrap(th_s[reg_k]), z_mid), dtype=float)
    levels = np.unique(np.r_[0.0, t_reg])
    n_lev = levels.size
    lev = np.searchsorted(levels, t_reg)
    # levels present at every parameter vertex: the regions touching it, 0 at the rims
    cnt_l, cnt_r = g_l1 - g_l0 + 1, g_r1 - g_r0 + 1
    rim = np.r_[vstart[:-1], vstart[1:] - 1]
    keys = np.unique(np.r_[(np.repeat(g_l0, cnt_l) + _ramp(cnt_l)) * n_lev
                           + np.repeat(lev, cnt_l),
                           (np.repeat(g_r0, cnt_r) + _ramp(cnt_r)) * n_lev
                           + np.repeat(lev, cnt_r),
                           rim * n_lev])
    k_gid, k_lev = keys // n_lev, keys % n_lev
    theta_v = cols[lay.vcol[k_gid]]
    r_v = np.asarray(casing.inner_radius(vz[k_gid]), dtype=float) + levels[k_lev] / cos_b
    vertices = np.column_stack([r_v * np.cos(theta_v), r_v * np.sin(theta_v), vz[k_gid]])

    def chains(g0: np.ndarray, g1: np.ndarray, lv: np.ndarray
               ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mesh vertices of level ``lv`` on parameter vertices ``g0..g1`` (one column)."""
        cnt = g1 - g0 + 1
        g = np.repeat(g0, cnt) + _ramp(cnt)
        span = np.repeat(vz[g1] - vz[g0], cnt)
        prog = np.where(span > 0.0, (vz[g] - np.repeat(vz[g0], cnt)) / np.where(
            span > 0.0, span, 1.0), 0.0)
        ids = np.searchsorted(keys, g * n_lev + np.repeat(lv, cnt))
        return ids, np.r_[0, np.cumsum(cnt)], prog

    def stacks(g: np.ndarray, lo: np.ndarray, hi: np.ndarray
               ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mesh vertices at parameter vertex ``g`` with levels in ``[lo, hi]``, ascending."""
        a = np.searchsorted(keys, g * n_lev + lo)
        b = np.searchsorted(keys, g * n_lev + hi, side='right')
        cnt = b - a
        ids = np.repeat(a, cnt) + _ramp(cnt)
        t = levels[k_lev[ids]]
        t0, t1 = np.repeat(levels[lo], cnt), np.repeat(levels[hi], cnt)
        return ids, np.r_[0, np.cumsum(cnt)], (t - t0) / (t1 - t0)

    tris: List[np.ndarray] = []
    want: List[np.ndarray] = []
    # outer regions, each flat in the plane of its strip
    tr, q = _zip_many(*chains(g_l0, g_l1, lev), *chains(g_r0, g_r1, lev))
    e_r = np.column_stack([np.cos(th_s), np.sin(th_s), np.zeros(n)])
    tris.append(tr)
    want.append(e_r[reg_k[q]])
    # inner wall: one planar quad per strip, level 0 at the rim vertices
    k, kk = np.arange(n), (np.arange(n) + 1) % n
    ib0, ib1 = np.searchsorted(keys, vstart[k] * n_lev), np.searchsorted(keys, vstart[kk] * n_lev)
    it0 = np.searchsorted(keys, (vstart[k + 1] - 1) * n_lev)
    it1 = np.searchsorted(keys, (vstart[kk + 1] - 1) * n_lev)
    tris += [np.column_stack([ib0, ib1, it1]), np.column_stack([ib0, it1, it0])]
    want += [-e_r, -e_r]
    # side walls: along column segments (g, g + 1) whose two sides differ ...
    nv = vz.size
    left = np.full(nv, -1, dtype=np.int64)
    right = np.full(nv, -1, dtype=np.int64)
    right[np.repeat(g_l0, cnt_l - 1) + _ramp(cnt_l - 1)] = np.repeat(lev, cnt_l - 1)
    left[np.repeat(g_r0, cnt_r - 1) + _ramp(cnt_r - 1)] = np.repeat(lev, cnt_r - 1)
    g = np.flatnonzero((left >= 0) & (right >= 0) & (left != right))
    th = cols[lay.vcol[g]]
    e_t = np.column_stack([-np.sin(th), np.cos(th), np.zeros(g.size)])
    w_a, w_b = [g], [g + 1]
    w_l, w_h = [np.minimum(left[g], right[g])], [np.maximum(left[g], right[g])]
    w_n = [np.where((left[g] > right[g])[:, None], e_t, -e_t)]
    # ... along the cuts between regions of one strip (the cut is region q's top) ...
    q = np.flatnonzero(~last & (lev != np.roll(lev, -1)))
    below, above = lev[q], lev[(q + 1) % lev.size]
    ths = th_s[reg_k[q]]
    e_t = np.column_stack([-np.sin(ths), np.cos(ths), np.zeros(q.size)])
    width = (th_next - cols)[reg_k[q]] * np.asarray(casing.outer_radius(vz[g_l1[q]]))
    up = -(vz[g_r1[q]] - vz[g_l1[q]])[:, None] * e_t
    up[:, 2] = width
    w_a.append(g_l1[q])
    w_b.append(g_r1[q])
    w_l.append(np.minimum(below, above))
    w_h.append(np.maximum(below, above))
    w_n.append(np.where((below > above)[:, None], up, -up))
    # ... and the rims, between the inner wall (level 0) and the bottom or top region
    for sel, ga, gb, nz in ((first, g_l0, g_r0, -1.0), (last, g_l1, g_r1, 1.0)):
        w_a.append(ga[sel])
        w_b.append(gb[sel])
        w_l.append(np.zeros(int(sel.sum()), dtype=np.int64))
        w_h.append(lev[sel])
        w_n.append(np.tile([0.0, 0.0, nz], (int(sel.sum()), 1)))
    wa, wb, wl, wh = (np.concatenate(x) for x in (w_a, w_b, w_l, w_h))
    tr, q = _zip_many(*stacks(wa, wl, wh), *stacks(wb, wl, wh))
    tris.append(tr)
    want.append(np.vstack(w_n)[q])
    faces = np.vstack(tris).astype(np.int64)
    desired = np.vstack(want)
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum('ij,ij->i', normal, desired) < 0.0
    faces[flip] = faces[flip][:, ::-1]
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    area = np.linalg.norm(normal, axis=1)
    tri = vertices[faces]
    volume = float(np.einsum('ij,ij->', tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))) / 6.0
    if not (np.all(area > 0.0) and volume > 0.0 and mesh.is_watertight
            and mesh.is_winding_consistent):
        raise CasingError('the feature layout cannot be meshed as a closed solid (features '
                          'that touch only at a corner or an edge make the wall '
                          'non-manifold); move them apart or let them overlap')
    return mesh


def _ramp(counts: np.ndarray) -> np.ndarray:
    """``0 .. c - 1`` for every count ``c``, concatenated.

    :param counts: non-negative integers.
    :returns: the ramps.
    """
    counts = np.asarray(counts, dtype=np.int64)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.cumsum(counts) - counts
    return np.arange(total) - np.repeat(starts, counts)
