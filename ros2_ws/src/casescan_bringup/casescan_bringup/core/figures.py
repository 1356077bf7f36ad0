"""PNG figures of the report: 3D path with rings, coverage maps, thickness and deviation maps.

Matplotlib with the Agg backend (no display needed). Maps are the casing unrolled: azimuth
(deg) across, height z (m) up, as in the paper's Figures 16-17.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Optional, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from .coverage import WallCoverage  # noqa: E402
from .design import DesignCasing  # noqa: E402
from .surfaces import SectionReport  # noqa: E402
from .thickness import ThicknessMap  # noqa: E402

DPI = 110


def _extent(theta_edges: np.ndarray, z_edges: np.ndarray) -> list[float]:
    return [float(np.degrees(theta_edges[0])), float(np.degrees(theta_edges[-1])),
            float(z_edges[0]), float(z_edges[-1])]


def path_figure(path: Path, positions: np.ndarray, ring_index: np.ndarray,
                trigger: np.ndarray, casing: Optional[DesignCasing]) -> Path:
    """3D scan path coloured by ring, scan moves solid, other moves dotted, casing wireframe.

    :param path: PNG file to write.
    :param positions: (P, 3) scanner positions in the workpiece frame, m.
    :param ring_index: (P,) ring of each pose.
    :param trigger: (P,) whether the scanner is triggered on the motion into each pose.
    :param casing: design casing for the wireframe, or None.
    :returns: ``path``.
    """
    fig = plt.figure(figsize=(8, 7), dpi=DPI)
    ax = fig.add_subplot(projection='3d')
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    ring_index = np.asarray(ring_index, dtype=int)
    trigger = np.asarray(trigger, dtype=bool)
    if casing is not None:
        t = np.linspace(0, 2 * math.pi, 73)
        for zz in np.linspace(0, casing.height, 7):
            for fn, style in ((casing.outer_radius, '-'), (casing.inner_radius, ':')):
                r = float(fn(zz))
                ax.plot(r * np.cos(t), r * np.sin(t), np.full_like(t, zz), style,
                        color='0.6', lw=0.6)
        for a in np.linspace(0, 2 * math.pi, 13)[:-1]:
            r0, r1 = float(casing.outer_radius(0)), float(casing.outer_radius(casing.height))
            ax.plot([r0 * math.cos(a), r1 * math.cos(a)], [r0 * math.sin(a), r1 * math.sin(a)],
                    [0, casing.height], color='0.6', lw=0.6)
    rings = np.unique(ring_index) if len(ring_index) else np.zeros(0, dtype=int)
    cmap = plt.get_cmap('tab10')
    for k, ring in enumerate(rings):
        idx = np.flatnonzero(ring_index == ring)
        if len(idx) == 0:
            continue
        colour = cmap(k % 10)
        seg_idx = idx[idx > 0]
        for scanning in (True, False):
            sel = seg_idx[trigger[seg_idx] == scanning]
            if len(sel) == 0:
                continue
            gap = np.full((len(sel), 3), np.nan)
            lines = np.stack([positions[sel - 1], positions[sel], gap], axis=1).reshape(-1, 3)
            ax.plot(lines[:, 0], lines[:, 1], lines[:, 2], '-' if scanning else ':',
                    color=colour if scanning else '0.3', lw=1.6 if scanning else 0.8)
        ax.scatter(positions[idx, 0], positions[idx, 1], positions[idx, 2], s=4, color=colour,
                   label=f'ring {int(ring)}')
    if len(positions):
        span = np.ptp(positions, axis=0).max() / 2 or 1.0
        centre = positions.mean(axis=0)
        ax.set_xlim(centre[0] - span, centre[0] + span)
        ax.set_ylim(centre[1] - span, centre[1] + span)
        ax.set_zlim(max(centre[2] - span, positions[:, 2].min() - 0.05), centre[2] + span)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.set_title(f'Scan path: {len(positions)} poses, {len(rings)} rings '
                 '(solid: scanning, dotted: adjust/rise)')
    if len(rings):
        ax.legend(loc='upper left', fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def coverage_figure(path: Path, walls: Sequence[WallCoverage]) -> Path:
    """Unrolled coverage maps, one panel per wall: covered fraction per cell.

    :param path: PNG file to write.
    :param walls: coverage of the walls to show.
    :returns: ``path``.
    """
    fig, axes = plt.subplots(len(walls), 1, figsize=(11, 3.2 * len(walls) + 0.6), dpi=DPI,
                             squeeze=False)
    cmap = ListedColormap(['#c0392b', '#f5b041', '#f7dc6f', '#82e0aa', '#1e8449']).with_extremes(
        bad='0.85')
    for ax, wall in zip(axes[:, 0], walls):
        im = ax.imshow(np.ma.masked_invalid(wall.grid), origin='lower', aspect='auto',
                       extent=_extent(wall.theta_edges, wall.z_edges), cmap=cmap, vmin=0,
                       vmax=1, interpolation='nearest')
        for region in wall.regions[:5]:
            ax.annotate(f'{region.area * 1e4:.1f} cm²', xy=(region.theta_start, region.z_max),
                        fontsize=7, color='k')
        ax.set_title(f'{wall.surface} wall: reconstruction rate {100 * wall.rate:.2f} % '
                     f'({len(wall.regions)} uncovered regions)')
        ax.set_xlabel('azimuth θ [deg]')
        ax.set_ylabel('height z [m]')
        fig.colorbar(im, ax=ax, label='covered fraction of cell')
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def thickness_figure(path: Path, tmap: ThicknessMap) -> Path:
    """Measured wall thickness map, mm.

    :returns: ``path``.
    """
    fig, ax = plt.subplots(figsize=(11, 4), dpi=DPI)
    data = np.ma.masked_invalid(tmap.measured * 1e3)
    cmap = plt.get_cmap('jet').with_extremes(bad='0.85')
    im = ax.imshow(data, origin='lower', aspect='auto', cmap=cmap,
                   extent=_extent(tmap.theta_edges, tmap.z_edges), interpolation='nearest')
    fig.colorbar(im, ax=ax, label='wall thickness [mm]')
    ax.set_title('Measured wall thickness (outer minus inner, along the wall normal)')
    ax.set_xlabel('azimuth θ [deg]')
    ax.set_ylabel('height z [m]')
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def deviation_figure(path: Path, tmap: ThicknessMap) -> Path:
    """Thickness deviation from the design (measured - design), µm, diverging colours.

    Cells across a feature edge (a step of the design thickness inside the cell, left out of
    the report's off-edge statistics) are drawn dark grey, cells without data light grey;
    the colour scale is the 99th percentile of the other cells.

    :returns: ``path``.
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch
    fig, ax = plt.subplots(figsize=(11, 4), dpi=DPI)
    edge = np.asarray(tmap.edge, dtype=bool) & np.isfinite(tmap.deviation)
    dev = np.where(edge, np.nan, tmap.deviation * 1e6)
    finite = dev[np.isfinite(dev)]
    limit = float(np.percentile(np.abs(finite), 99)) if len(finite) else 1.0
    limit = limit if limit > 0 else 1.0
    cmap = plt.get_cmap('RdBu_r').with_extremes(bad='0.85')
    extent = _extent(tmap.theta_edges, tmap.z_edges)
    im = ax.imshow(np.ma.masked_invalid(dev), origin='lower', aspect='auto', cmap=cmap,
                   vmin=-limit, vmax=limit, extent=extent, interpolation='nearest')
    ax.imshow(np.ma.masked_where(~edge, np.ones(edge.shape)), origin='lower', aspect='auto',
              cmap=ListedColormap(['0.35']), extent=extent, interpolation='nearest')
    fig.colorbar(im, ax=ax, label='thickness deviation [µm]')
    ax.legend(handles=[Patch(color='0.35', label='feature edge in the cell'),
                       Patch(color='0.85', label='no data')], loc='lower right',
              bbox_to_anchor=(1.0, 1.0), ncol=2, fontsize=7, frameon=False)
    ax.set_title('Wall thickness deviation from the design (measured - design)', loc='left')
    ax.set_xlabel('azimuth θ [deg]')
    ax.set_ylabel('height z [m]')
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def image_stats(path: Path) -> dict[str, Any]:
    """Size and content statistics of a PNG (to check a figure is not blank).

    :returns: ``width``, ``height``, ``std`` of the grey levels, ``colours`` (distinct RGB
        values) and ``non_white`` (fraction of pixels that are not white).
    """
    img = plt.imread(str(path))[..., :3]
    grey = img.mean(axis=2)
    rgb = (img * 255).astype(np.uint8).reshape(-1, 3)
    return {'width': int(img.shape[1]), 'height': int(img.shape[0]), 'std': float(grey.std()),
            'colours': int(len(np.unique(rgb, axis=0))),
            'non_white': float((grey < 0.98).mean())}


def section_figure(path: Path, report: SectionReport) -> Path:
    """Coverage per section and surface (bars) and wall-thickness errors per section.

    :param path: PNG file to write.
    :param report: the per-section report.
    :returns: ``path``.
    """
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 4.8), dpi=DPI)
    names = list(report.sections)
    rates = [100.0 * report.sections[n].rate for n in names]
    planned = [100.0 * (report.sections[n].planned_rate or 0.0) for n in names]
    y = np.arange(len(names))
    ax0.barh(y + 0.2, rates, height=0.4, color='#5dade2', label='whole surface')
    ax0.barh(y - 0.2, planned, height=0.4, color='#1e8449', label='planned part')
    ax0.set_yticks(y, names, fontsize=8)
    ax0.invert_yaxis()
    ax0.set_xlim(0, 100)
    ax0.axvline(99.5, color='k', lw=0.6, ls=':')
    ax0.set_xlabel('reconstruction rate [%]')
    ax0.set_title('coverage per section and surface')
    ax0.legend(fontsize=8, loc='lower left')
    data = [np.abs(t.deviation[np.isfinite(t.deviation) & ~t.edge]) * 1e6
            for t in report.thickness]
    if data and any(len(d) for d in data):
        ax1.boxplot([d if len(d) else [np.nan] for d in data], orientation='horizontal',
                    whis=(5, 95), showfliers=False)
        ax1.set_yticks(np.arange(1, len(data) + 1), [t.section for t in report.thickness])
        ax1.axvline(15.0, color='r', lw=0.6, ls=':')
        ax1.set_xlabel('|measured - design| thickness, off feature edges [µm] (5-95 %)')
    else:
        ax1.text(0.5, 0.5, 'no wall section with both walls measured', ha='center',
                 transform=ax1.transAxes)
    ax1.set_title('wall thickness error per section')
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
