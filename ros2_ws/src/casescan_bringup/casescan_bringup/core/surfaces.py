"""Coverage and wall thickness on the design surface of a casing planned per section.

A casing given as a mesh has the mesh as its design surface; a parametric casing (a section
list) has its wall profile's surfaces of revolution. This module samples that design
surface, labels every sample with the profile segment it belongs to (outer wall, inner
wall or a radial face, and so a section), and computes from the measured points:

* **Coverage** per surface (``'outer'``, ``'inner'``, ``'face'``) and per section: the share
  of the samples, about ``spacing`` apart, with a measured point within ``tolerance``; over
  the whole surface and over its *planned* part (the segments the plan has rings on,
  within the field of those rings; what the plan leaves out is listed by the plan).
* **Wall thickness** per wall section, normal to the section's outer wall: per map cell
  ``(theta, s)`` (``s`` along the outer segment's generatrix) the median offset of the outer
  points from the outer segment's line minus that of the inner points, along the segment's
  normal, against the design thickness there (a mesh: the line through the mesh's material,
  :class:`~casescan_planner.core.wallthickness.MeshThickness`; a profile: the section
  polygon). A cell whose design thickness varies by more than ``edge_tolerance`` over its
  sub-points straddles a feature edge (or the end of the section) and is left out of the
  off-edge statistics.

Mesh samples: every triangle gets about ``area / spacing^2`` uniform random points (a fixed
seed). A triangle belongs to the nearest profile segment (meridian distance of its
centroid) whose material normal agrees with the triangle's within 45 deg; triangles facing
elsewhere (the side walls of pockets and bosses) are not part of any surface's coverage.
Measured points take the label of the nearest design sample. Workpiece frame, m, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from casescan_planner.core.field import field_size
from casescan_planner.core.kinds import RING_SURFACES
from casescan_planner.core.profile import ProfileSegment, WallProfile
from casescan_planner.core.wallthickness import MeshThickness, wall_points

from ..errors import ReportError
from .thickness import deviation_stats, group_median as _group_median

#: Normals of a triangle and its segment must agree within this angle.
NORMAL_AGREEMENT = math.radians(45.0)
#: Measured points farther than this from every design sample are stray, m.
STRAY_DISTANCE = 0.003
#: Largest design-surface sample count (memory).
MAX_SAMPLES = 40_000_000


@dataclass
class DesignSurface:
    """Samples of a casing's design surface, labelled by profile segment.

    :ivar profile: the wall profile.
    :ivar points: ``(S, 3)`` sample positions, m.
    :ivar segment: ``(S,)`` profile segment index, -1 for feature side walls.
    :ivar area: design area each sample stands for, m^2.
    :ivar source: ``'mesh'`` or ``'profile'``.
    """

    profile: WallProfile
    points: np.ndarray
    segment: np.ndarray
    area: float
    source: str

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(len(self.points))

    @property
    def surface(self) -> np.ndarray:
        """``(S,)`` index into ``RING_SURFACES`` of each sample (-1: unlabelled)."""
        codes = np.array([RING_SURFACES.index(s.wall) for s in self.profile.segments])
        return np.where(self.segment >= 0, codes[np.maximum(self.segment, 0)], -1)

    @classmethod
    def from_profile(cls, profile: WallProfile, spacing: float) -> 'DesignSurface':
        """Sample the surfaces of revolution of a profile on a regular grid.

        :param profile: the wall profile.
        :param spacing: sample spacing along the generatrix and the circumference, m.
        :returns: the samples.
        :raises ReportError: on more than :data:`MAX_SAMPLES` samples.
        """
        pts, seg = [], []
        for s in profile.segments:
            n_s = max(1, int(round(s.length / spacing)))
            u = (np.arange(n_s) + 0.5) / n_s
            rz = s.point_at(u)
            counts = np.maximum(8, np.round(2.0 * np.pi * rz[:, 0] / spacing)).astype(int)
            total = int(counts.sum())
            if total + sum(len(p) for p in pts) > MAX_SAMPLES:
                raise ReportError(f'sampling at {spacing} m gives more than {MAX_SAMPLES} '
                                  'design samples; use a larger spacing')
            row = np.repeat(np.arange(n_s), counts)
            start = np.cumsum(counts) - counts
            k = np.arange(total) - np.repeat(start, counts)
            th = (k + 0.5) * (2.0 * np.pi / counts[row])
            r, z = rz[row, 0], rz[row, 1]
            pts.append(np.column_stack([r * np.cos(th), r * np.sin(th), z]))
            seg.append(np.full(total, s.index))
        points = np.vstack(pts)
        area = sum(s.area for s in profile.segments) / max(1, len(points))
        return cls(profile, points, np.concatenate(seg), float(area), 'profile')

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, profile: WallProfile, spacing: float,
                  seed: int = 0) -> 'DesignSurface':
        """Sample a mesh uniformly and label the samples by profile segment.

        :param mesh: the design mesh, workpiece frame.
        :param profile: its wall profile (the fit of the mesh).
        :param spacing: about one sample per ``spacing^2`` of area, m.
        :param seed: random seed of the sampling.
        :returns: the samples.
        :raises ReportError: on more than :data:`MAX_SAMPLES` samples.
        """
        areas = np.asarray(mesh.area_faces, dtype=float)
        total_area = float(areas.sum())
        if total_area / (spacing * spacing) > MAX_SAMPLES:
            raise ReportError(f'sampling at {spacing} m gives more than {MAX_SAMPLES} design '
                              'samples; use a larger spacing')
        label = label_triangles(mesh, profile)
        rng = np.random.default_rng(seed)
        expect = areas / (spacing * spacing)
        counts = np.floor(expect + rng.random(len(expect))).astype(np.int64)
        tri = np.repeat(np.arange(len(areas)), counts)
        a, b = rng.random(len(tri)), rng.random(len(tri))
        flip = a + b > 1.0
        a[flip], b[flip] = 1.0 - a[flip], 1.0 - b[flip]
        v = mesh.triangles[tri]
        points = v[:, 0] + a[:, None] * (v[:, 1] - v[:, 0]) + b[:, None] * (v[:, 2] - v[:, 0])
        return cls(profile, points, label[tri], total_area / max(1, len(points)), 'mesh')


def _segment_distance(profile: WallProfile, rz: np.ndarray) -> np.ndarray:
    """Meridian distance of points to every profile segment, ``(M, segments)``, m."""
    out = np.empty((len(rz), len(profile.segments)))
    for j, s in enumerate(profile.segments):
        a, b = np.asarray(s.start), np.asarray(s.end)
        e = b - a
        t = np.clip(((rz - a) @ e) / float(e @ e), 0.0, 1.0)
        out[:, j] = np.linalg.norm(rz - (a + t[:, None] * e), axis=1)
    return out


def label_triangles(mesh: trimesh.Trimesh, profile: WallProfile) -> np.ndarray:
    """Profile segment of every mesh triangle (see the module docstring).

    :param mesh: the mesh, workpiece frame.
    :param profile: its wall profile.
    :returns: ``(F,)`` segment index, -1 where no segment's normal agrees.
    """
    c = mesh.triangles_center
    n = mesh.face_normals
    r = np.hypot(c[:, 0], c[:, 1])
    er = np.column_stack([c[:, 0], c[:, 1]]) / np.maximum(r, 1e-12)[:, None]
    n_r = n[:, 0] * er[:, 0] + n[:, 1] * er[:, 1]
    rz = np.column_stack([r, c[:, 2]])
    out = np.full(len(c), -1, dtype=np.int64)
    best = np.full(len(c), np.inf)
    cos_ok = math.cos(NORMAL_AGREEMENT)
    for start in range(0, len(c), 200_000):
        sl = slice(start, start + 200_000)
        d = _segment_distance(profile, rz[sl])
        for j, s in enumerate(profile.segments):
            agree = n_r[sl] * s.normal[0] + n[sl, 2] * s.normal[1] >= cos_ok
            take = agree & (d[:, j] < best[sl])
            idx = np.flatnonzero(take) + start
            out[idx] = j
            best[idx] = d[take, j]
    return out


def planned_mask(design: DesignSurface, plan: Any, scanner: Any) -> np.ndarray:
    """Return the samples the plan's rings are meant to cover.

    A wall segment is planned within the field of its rings (``[s - h / 2, s + h / 2]``
    along the generatrix around each ring's field centre, ``h`` the field height at the
    ring's standoff); a face is planned when it has a face ring.

    :param design: the design samples.
    :param plan: the plan (:class:`casescan_planner.core.plan.ScanPlan`).
    :param scanner: its scanner model.
    :returns: ``(S,)`` bool.
    """
    mask = np.zeros(len(design), dtype=bool)
    if plan is None or scanner is None:
        return mask
    prof = design.profile
    rz = np.column_stack([np.hypot(design.points[:, 0], design.points[:, 1]),
                          design.points[:, 2]])
    for j, seg in enumerate(prof.segments):
        rings = [r for r in plan.rings if r.segment == j]
        if not rings:
            continue
        sel = design.segment == j
        if seg.kind == 'face':
            mask |= sel
            continue
        s = _slant(seg, rz[sel])
        ok = np.zeros(int(sel.sum()), dtype=bool)
        for r in rings:
            c = float(_slant(seg, np.array([[r.radius, r.height]]))[0])
            h = field_size(scanner, r.standoff or scanner.standoff)[1]
            ok |= (s >= c - 0.5 * h) & (s <= c + 0.5 * h)
        mask[np.flatnonzero(sel)[ok]] = True
    return mask


def _slant(seg: ProfileSegment, rz: np.ndarray) -> np.ndarray:
    """Slant coordinate along a wall segment from its bottom point, m."""
    (r0, z0), beta = seg.bottom, seg.beta
    return (rz[:, 0] - r0) * math.sin(beta) + (rz[:, 1] - z0) * math.cos(beta)


@dataclass
class SurfaceCoverage:
    """Coverage of one surface kind or one section.

    :ivar name: ``'outer'``, ``'inner'``, ``'face'`` or a section name.
    :ivar samples: design samples.
    :ivar covered: covered samples.
    :ivar planned: samples of the planned part.
    :ivar planned_covered: covered samples of the planned part.
    :ivar area: design area, m^2.
    :ivar points: measured points assigned to it.
    """

    name: str
    samples: int
    covered: int
    planned: int
    planned_covered: int
    area: float
    points: int

    @property
    def rate(self) -> float:
        """Reconstruction rate over the whole surface, 0..1."""
        return self.covered / self.samples if self.samples else 0.0

    @property
    def planned_rate(self) -> Optional[float]:
        """Reconstruction rate over the planned part, 0..1 (None if nothing planned)."""
        return self.planned_covered / self.planned if self.planned else None

    def summary(self) -> Dict[str, Any]:
        """JSON-ready summary."""
        return {'reconstruction_rate': self.rate, 'planned_rate': self.planned_rate,
                'samples': self.samples, 'covered_samples': self.covered,
                'planned_samples': self.planned, 'design_area_m2': self.area,
                'points': self.points}


@dataclass
class SectionThickness:
    """Measured against design thickness of one wall section, per map cell.

    :ivar section: section name.
    :ivar nominal: the profile's nominal thickness, m.
    :ivar measured: ``(n_s, n_theta)`` measured thickness, m (NaN: a wall unmeasured).
    :ivar design: ``(n_s, n_theta)`` design thickness at the cell centre, m.
    :ivar edge: ``(n_s, n_theta)`` the design varies inside the cell.
    :ivar s_edges: ``(n_s + 1,)`` slant coordinate edges along the outer segment, m.
    :ivar theta_edges: ``(n_theta + 1,)`` rad.
    """

    section: str
    nominal: float
    measured: np.ndarray
    design: np.ndarray
    edge: np.ndarray
    s_edges: np.ndarray
    theta_edges: np.ndarray

    @property
    def deviation(self) -> np.ndarray:
        """Measured minus design, m."""
        return self.measured - self.design

    def stats(self, off_edges: bool = True) -> Dict[str, Any]:
        """Error statistics over the measured cells (off feature edges by default)."""
        dev = self.deviation
        sel = np.isfinite(dev) & (~self.edge if off_edges else True)
        return deviation_stats(dev[sel])


DesignThickness = Any


def section_thickness(profile: WallProfile, section: Any, outer_pts: np.ndarray,
                      inner_pts: np.ndarray, cell: float, design: DesignThickness,
                      edge_tolerance: float = 1e-6) -> SectionThickness:
    """Thickness map of one wall section (see the module docstring).

    :param profile: the wall profile.
    :param section: the section (:class:`casescan_planner.core.profile.Section`).
    :param outer_pts: ``(N, 3)`` measured points on its outer segment, m.
    :param inner_pts: ``(M, 3)`` measured points on its inner segments, m.
    :param cell: map cell size along the generatrix and the arc, m.
    :param design: ``design(segment_index, u (K,), theta (K,)) -> (K,)`` design thickness
        normal to the segment, m (``u`` along the segment from its start).
    :param edge_tolerance: m.
    :returns: the map.
    """
    seg = profile.segments[section.main]
    L = seg.length
    n_s = max(1, int(round(L / cell)))
    r_mid = 0.5 * (seg.start[0] + seg.end[0])
    n_t = max(8, int(round(2.0 * math.pi * r_mid / cell)))
    s_edges = np.linspace(0.0, L, n_s + 1)
    t_edges = np.linspace(0.0, 2.0 * math.pi, n_t + 1)
    nr, nz = seg.normal
    (r0, z0) = seg.bottom
    size = n_s * n_t
    med = []
    for pts in (np.asarray(outer_pts, float).reshape(-1, 3),
                np.asarray(inner_pts, float).reshape(-1, 3)):
        r = np.hypot(pts[:, 0], pts[:, 1])
        th = np.mod(np.arctan2(pts[:, 1], pts[:, 0]), 2.0 * math.pi)
        s = (r - r0) * math.sin(seg.beta) + (pts[:, 2] - z0) * math.cos(seg.beta)
        d = (r - r0) * nr + (pts[:, 2] - z0) * nz
        row = np.floor(s / L * n_s).astype(np.int64)
        col = np.clip(np.floor(th / (2.0 * math.pi) * n_t).astype(np.int64), 0, n_t - 1)
        ok = (row >= 0) & (row < n_s)
        med.append(_group_median(row[ok] * n_t + col[ok], d[ok], size))
    measured = (med[0] - med[1]).reshape(n_s, n_t)
    # design thickness at 3 x 3 sub-points of every cell; u runs from the segment's start
    frac = np.array([0.1, 0.5, 0.9])
    S, T, FS, FT = np.meshgrid(np.arange(n_s), np.arange(n_t), frac, frac, indexing='ij')
    s_sub = (S + FS) * (L / n_s)
    t_sub = (T + FT) * (2.0 * math.pi / n_t)
    up = seg.start[1] <= seg.end[1] if seg.start[1] != seg.end[1] else True
    u_sub = s_sub / L if up else 1.0 - s_sub / L
    th_sub = design(seg.index, u_sub.ravel(), t_sub.ravel()).reshape(S.shape)
    design_c = th_sub[:, :, 1, 1]
    rng = np.nanmax(th_sub.reshape(n_s, n_t, 9), axis=2) - \
        np.nanmin(th_sub.reshape(n_s, n_t, 9), axis=2)
    edge = ~(rng <= edge_tolerance)
    return SectionThickness(section=section.name, nominal=float(section.thickness),
                            measured=measured, design=design_c, edge=edge, s_edges=s_edges,
                            theta_edges=t_edges)


def mesh_design_thickness(profile: WallProfile, tool: MeshThickness) -> DesignThickness:
    """Design thickness of a mesh: the line through its material normal to a segment.

    :param profile: the wall profile.
    :param tool: ray scene of the mesh.
    :returns: ``design(segment_index, u, theta)`` for :func:`section_thickness`.
    """
    def design(index: int, u: np.ndarray, theta: np.ndarray) -> np.ndarray:
        pts, into = wall_points(profile, index, np.clip(u, 1e-6, 1.0 - 1e-6), theta)
        thick, _ = tool.through(pts, into)
        return np.asarray(thick, dtype=float)
    return design


def profile_design_thickness(profile: WallProfile) -> DesignThickness:
    """Design thickness of a parametric casing: measured in its section polygon.

    :param profile: the wall profile.
    :returns: ``design(segment_index, u, theta)`` for :func:`section_thickness`.
    """
    def design(index: int, u: np.ndarray, theta: np.ndarray) -> np.ndarray:
        return profile.thickness_at(index, np.clip(u, 1e-6, 1.0 - 1e-6))
    return design


@dataclass
class SectionReport:
    """Coverage per surface and section, thickness per wall section.

    :ivar design: the design samples.
    :ivar surfaces: coverage per surface kind.
    :ivar sections: coverage per section name.
    :ivar thickness: thickness maps of the wall sections.
    :ivar labels: ``(N,)`` segment index of each measured point (-1: stray).
    :ivar left_out: what the plan left out (its lines).
    """

    design: DesignSurface
    surfaces: Dict[str, SurfaceCoverage]
    sections: Dict[str, SurfaceCoverage]
    thickness: List[SectionThickness] = field(default_factory=list)
    labels: Optional[np.ndarray] = None
    left_out: Tuple[str, ...] = ()

    def summary(self) -> Dict[str, Any]:
        """JSON-ready summary: coverage, thickness, what was left out."""
        all_dev = np.concatenate([t.deviation[np.isfinite(t.deviation) & ~t.edge].ravel()
                                  for t in self.thickness]) if self.thickness else np.zeros(0)
        every = np.concatenate([t.deviation[np.isfinite(t.deviation)].ravel()
                                for t in self.thickness]) if self.thickness else np.zeros(0)
        return {
            'design_surface': {'source': self.design.source, 'samples': len(self.design),
                               'unlabelled_samples': int(np.sum(self.design.segment < 0))},
            'coverage': {k: v.summary() for k, v in self.surfaces.items()},
            'sections': {k: v.summary() for k, v in self.sections.items()},
            'thickness': {
                'off_feature_edges': deviation_stats(all_dev), 'all_cells': deviation_stats(every),
                'sections': {t.section: {'nominal_m': t.nominal,
                                         'off_feature_edges': t.stats(True),
                                         'all_cells': t.stats(False)}
                             for t in self.thickness}},
            'left_out': list(self.left_out)}


def section_report(points: np.ndarray, design: DesignSurface, *, plan: Any = None,
                   scanner: Any = None, thickness: Optional[DesignThickness] = None,
                   tolerance: float = 0.001, cell: float = 0.005) -> SectionReport:
    """Coverage per surface and section and thickness per wall section (module docstring).

    :param points: ``(N, 3)`` measured points, workpiece frame, m.
    :param design: the design samples.
    :param plan: the plan (its rings give the planned part; its ``left_out`` lines).
    :param scanner: the plan's scanner model.
    :param thickness: the design thickness function (None: no thickness maps).
    :param tolerance: coverage distance, m.
    :param cell: thickness map cell, m.
    :returns: the report.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    prof = design.profile
    covered = np.zeros(len(design), dtype=bool)
    labels = np.full(len(pts), -1, dtype=np.int64)
    if len(pts):
        tree = cKDTree(pts)
        d, _ = tree.query(design.points, k=1, distance_upper_bound=tolerance, workers=-1)
        covered = np.isfinite(d)
        del tree
        stree = cKDTree(design.points)
        dist = np.empty(len(pts))
        near = np.empty(len(pts), dtype=np.int64)
        for start in range(0, len(pts), 2_000_000):
            dd, ii = stree.query(pts[start:start + 2_000_000], k=1, workers=-1)
            dist[start:start + 2_000_000], near[start:start + 2_000_000] = dd, ii
        labels = np.where(dist <= STRAY_DISTANCE, design.segment[near], -1)
    planned = planned_mask(design, plan, scanner)
    surf = design.surface
    seg_wall = np.array([RING_SURFACES.index(s.wall) for s in prof.segments])
    point_surf = np.where(labels >= 0, seg_wall[np.maximum(labels, 0)], -1)
    surfaces: Dict[str, SurfaceCoverage] = {}
    for code, name in enumerate(RING_SURFACES):
        sel = surf == code
        if not sel.any():
            continue
        surfaces[name] = SurfaceCoverage(
            name, int(sel.sum()), int(covered[sel].sum()), int((sel & planned).sum()),
            int((sel & planned & covered).sum()), float(sel.sum() * design.area),
            int(np.sum(point_surf == code)))
    sections: Dict[str, SurfaceCoverage] = {}
    for sec in prof.sections:
        for wall in RING_SURFACES:
            segs = [i for i in sec.segments if prof.segments[i].wall == wall]
            if not segs:
                continue
            sel = np.isin(design.segment, segs)
            if not sel.any():
                continue
            key = f'{sec.name} / {wall}'
            sections[key] = SurfaceCoverage(
                key, int(sel.sum()), int(covered[sel].sum()), int((sel & planned).sum()),
                int((sel & planned & covered).sum()), float(sel.sum() * design.area),
                int(np.isin(labels, segs).sum()))
    maps: List[SectionThickness] = []
    if thickness is not None and len(pts):
        for sec in prof.sections:
            if sec.kind not in ('cone', 'cylinder'):
                continue
            inner = [i for i in sec.segments if prof.segments[i].wall == 'inner']
            if not inner:
                continue
            o, i_ = labels == sec.main, np.isin(labels, inner)
            if not o.any() or not i_.any():
                continue
            maps.append(section_thickness(prof, sec, pts[o], pts[i_], cell, thickness))
    return SectionReport(design=design, surfaces=surfaces, sections=sections, thickness=maps,
                         labels=labels,
                         left_out=tuple(getattr(plan, 'left_out', ()) if plan else ()))


def design_surface_of(casing: Any, spacing: float) -> Tuple[DesignSurface, DesignThickness]:
    """Return the design surface and design thickness of a casing planned per section.

    A mesh casing's design surface is its mesh (thickness through the mesh), a section
    list's its profile (thickness in the section polygon).

    :param casing: ``MeshCasing`` or ``ProfileCasing`` (anything with ``profile``; a
        ``wall_mesh`` makes it a mesh casing).
    :param spacing: sample spacing, m.
    :returns: ``(design surface, design thickness function)``.
    :raises ReportError: when the casing has no profile.
    """
    profile = getattr(casing, 'profile', None)
    if not isinstance(profile, WallProfile):
        raise ReportError(f'casing {type(casing).__name__} has no wall profile')
    mesh = getattr(casing, 'wall_mesh', None)
    if isinstance(mesh, trimesh.Trimesh):
        tool = getattr(casing, 'thickness_tool', None) or MeshThickness(mesh)
        return (DesignSurface.from_mesh(mesh, profile, spacing),
                mesh_design_thickness(profile, tool))
    return DesignSurface.from_profile(profile, spacing), profile_design_thickness(profile)


def coverage_rows(report: SectionReport) -> List[Tuple[str, str, str, str]]:
    """Rows ``(name, rate, planned rate, samples)`` of the coverage tables (text)."""
    rows = []
    for cov in list(report.surfaces.values()) + list(report.sections.values()):
        pr = cov.planned_rate
        rows.append((cov.name, f'{100 * cov.rate:.3f} %',
                     'n/a' if pr is None else f'{100 * pr:.3f} %', str(cov.samples)))
    return rows


def surfaces_of(summary: Dict[str, Any]) -> Sequence[str]:
    """Surface names present in a section summary's coverage (outer, inner, face)."""
    return [s for s in RING_SURFACES if s in summary.get('coverage', {})]
