"""Heat maps on the part: the casing mesh coloured by coverage and by thickness deviation.

The mesh (:func:`wall_grid_mesh`) has one vertex at the centre of every cell of the report's
unrolled (theta, z) map on each wall, on the design surface (features included), so every
vertex carries exactly the value of its cell and the colours show the report's numbers
(between vertices the viewer blends them):

- coverage: the covered fraction of the cell's design samples on the vertex's wall
  (:attr:`WallCoverage.grid`); a cell with less than half of its samples covered is an
  uncovered cell of the report (its uncovered regions are made of them) and is drawn in
  :data:`UNCOVERED_RGB`; covered cells run from :data:`COVERED_LOW_RGB` (half covered) to
  :data:`COVERED_HIGH_RGB` (fully covered).
- thickness deviation: measured - design wall thickness of the cell
  (:attr:`ThicknessMap.deviation`), a diverging scale (matplotlib ``RdBu_r``: blue thinner,
  red thicker than the design) symmetric about 0 up to ``limit`` (values beyond saturate).

Cells without a value (no design sample, a wall not evaluated, thickness not measured) are
drawn in :data:`NO_DATA_RGB`. The meshes are written as PLY with vertex colours and as GLB
(glTF 2.0 binary; its root node turns the workpiece z axis to glTF's y-up, so glTF viewers
show the casing standing).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np
import trimesh

from .coverage import INNER, OUTER

#: Colour of an uncovered cell (covered fraction < 0.5), RGB 0..255.
UNCOVERED_RGB = (214, 39, 40)
#: Colour of a half-covered cell (fraction 0.5), RGB.
COVERED_LOW_RGB = (186, 228, 179)
#: Colour of a fully covered cell (fraction 1), RGB.
COVERED_HIGH_RGB = (0, 109, 44)
#: Colour of a vertex without a value (off the walls, no samples, thickness not measured).
NO_DATA_RGB = (150, 150, 150)
#: Below this covered fraction a map cell is uncovered (as in ``uncovered_regions``).
UNCOVERED_BELOW = 0.5
#: matplotlib colormap of the thickness deviation.
DEVIATION_CMAP = 'RdBu_r'
#: Largest vertex count of a heat-map mesh (every k-th map cell gets a vertex above it).
MAX_VERTICES = 400_000
#: glTF is y-up: the GLB's root node maps the workpiece frame (z up) to it.
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                         [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def coverage_colours(fraction: np.ndarray) -> np.ndarray:
    """RGB of covered fractions.

    :param fraction: (N,) covered fraction of a map cell, 0..1, NaN for no value.
    :returns: (N, 3) uint8.
    """
    f = np.asarray(fraction, dtype=float).reshape(-1)
    out = np.tile(np.array(NO_DATA_RGB, dtype=float), (len(f), 1))
    known = np.isfinite(f)
    low = known & (f < UNCOVERED_BELOW)
    out[low] = UNCOVERED_RGB
    high = known & ~low
    s = ((np.clip(f[high], UNCOVERED_BELOW, 1.0) - UNCOVERED_BELOW)
         / (1.0 - UNCOVERED_BELOW))[:, None]
    out[high] = (1.0 - s) * np.array(COVERED_LOW_RGB) + s * np.array(COVERED_HIGH_RGB)
    return np.round(out).astype(np.uint8)


def deviation_lut(n: int = 256) -> np.ndarray:
    """(n, 3) uint8 colours of :data:`DEVIATION_CMAP` from -limit (row 0) to +limit."""
    from matplotlib import colormaps
    return np.round(colormaps[DEVIATION_CMAP](np.linspace(0.0, 1.0, n))[:, :3] * 255.0
                    ).astype(np.uint8)


def deviation_colours(deviation: np.ndarray, limit: float) -> np.ndarray:
    """RGB of thickness deviations on the symmetric scale [-limit, limit].

    :param deviation: (N,) measured - design thickness, m, NaN for no value.
    :param limit: half-range of the scale, m, > 0.
    :returns: (N, 3) uint8.
    """
    from matplotlib import colormaps
    d = np.asarray(deviation, dtype=float).reshape(-1)
    out = np.tile(np.array(NO_DATA_RGB, dtype=np.uint8), (len(d), 1))
    known = np.isfinite(d)
    u = np.clip(0.5 + 0.5 * d[known] / limit, 0.0, 1.0)
    out[known] = np.round(colormaps[DEVIATION_CMAP](u)[:, :3] * 255.0).astype(np.uint8)
    return out


def nice_limit(value: Optional[float], floor: float = 1e-6) -> float:
    """Smallest 1, 2 or 5 x 10^k at or above ``value`` (and ``floor``), m."""
    v = max(float(value or 0.0), floor)
    k = math.floor(math.log10(v))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0 ** k >= v * (1.0 - 1e-12):
            return m * 10.0 ** k
    return 10.0 ** (k + 1)


@dataclass
class HeatMaps:
    """The heat-map mesh and its per-vertex values and colours.

    :ivar mesh: the wall mesh (:func:`wall_grid_mesh`), workpiece frame, m (no colours).
    :ivar wall: (V,) :data:`OUTER` or :data:`INNER` per vertex.
    :ivar coverage: (V,) covered fraction of the vertex's cell, NaN without a value.
    :ivar deviation: (V,) thickness deviation of the vertex's cell, m, NaN without a value.
    :ivar deviation_limit: half-range of the deviation scale, m.
    :ivar spacing: map cell size times the stride of the mesh (about its vertex spacing), m.
    """

    mesh: trimesh.Trimesh
    wall: np.ndarray
    coverage: np.ndarray
    deviation: np.ndarray
    deviation_limit: float
    spacing: float

    @property
    def coverage_rgb(self) -> np.ndarray:
        """(V, 3) uint8 coverage colours."""
        return coverage_colours(self.coverage)

    @property
    def deviation_rgb(self) -> np.ndarray:
        """(V, 3) uint8 thickness-deviation colours."""
        return deviation_colours(self.deviation, self.deviation_limit)

    def vertex_area(self) -> np.ndarray:
        """(V,) surface area each vertex stands for (a third of its faces'), m^2."""
        area = np.zeros(len(self.mesh.vertices))
        np.add.at(area, self.mesh.faces.reshape(-1),
                  np.repeat(self.mesh.area_faces / 3.0, 3))
        return area

    def covered_fraction_by_colour(self, surface: str) -> float:
        """Area fraction of a wall's vertices drawn as covered (not uncovered, with a value)."""
        lab = OUTER if surface == 'outer' else INNER
        a = self.vertex_area()
        on = (self.wall == lab) & np.isfinite(self.coverage)
        covered = on & (self.coverage >= UNCOVERED_BELOW)
        return float(a[covered].sum() / a[on].sum()) if a[on].sum() > 0 else 0.0

    def scales(self) -> dict[str, Any]:
        """Return the colour scales, JSON-ready (summary and the HTML legend)."""
        return {
            'coverage': {'uncovered_below': UNCOVERED_BELOW, 'uncovered_rgb': UNCOVERED_RGB,
                         'covered_low_rgb': COVERED_LOW_RGB,
                         'covered_high_rgb': COVERED_HIGH_RGB, 'no_data_rgb': NO_DATA_RGB},
            'thickness_deviation': {'colormap': DEVIATION_CMAP,
                                    'limit_m': self.deviation_limit,
                                    'no_data_rgb': NO_DATA_RGB},
            'mesh_spacing_m': self.spacing, 'vertices': int(len(self.mesh.vertices)),
            'faces': int(len(self.mesh.faces))}


GridMesh = tuple[trimesh.Trimesh, np.ndarray, np.ndarray, np.ndarray, int]


def wall_grid_mesh(casing: Any, theta_edges: np.ndarray, z_edges: np.ndarray,
                   max_vertices: int = MAX_VERTICES) -> GridMesh:
    """Build a closed mesh of the walls with a vertex at the centre of every map cell.

    Outer-wall vertices lie on the design outer surface (milled features recessed or proud:
    ``inner_radius + (outer_radius - inner_radius) * design_thickness / nominal``, as
    :func:`~casescan_bringup.core.coverage.classify_points` places it), inner-wall vertices
    on the inner radius; the columns are the map's cell centres in theta (closed around the
    axis), the rows its cell centres in z plus the two ends (z = 0 and the height, with the
    values of the end rows). The end faces join the walls; faces are oriented out of the
    material. Every ``stride``-th cell (1 unless the mesh would exceed ``max_vertices``)
    gets a vertex.

    :returns: the mesh (workpiece frame, m), per vertex the wall (:data:`OUTER` or
        :data:`INNER`), map row and map column, and the stride.
    """
    n_theta, n_z = len(theta_edges) - 1, len(z_edges) - 1
    stride = 1
    while 2 * (n_theta // stride) * (n_z // stride + 2) > max_vertices:
        stride += 1
    cols = np.arange(stride // 2, n_theta, stride)
    rows_c = np.arange(stride // 2, n_z, stride)
    theta = 0.5 * (theta_edges[cols] + theta_edges[cols + 1])
    z = np.concatenate([[z_edges[0]], 0.5 * (z_edges[rows_c] + z_edges[rows_c + 1]),
                        [z_edges[-1]]])
    rows = np.concatenate([[rows_c[0]], rows_c, [rows_c[-1]]])
    nr, nc = len(z), len(theta)
    tt, zz = np.meshgrid(theta, z)                  # (nr, nc)
    r_in = np.asarray(casing.inner_radius(zz), dtype=float) * np.ones_like(zz)
    r_out = np.asarray(casing.outer_radius(zz), dtype=float) * np.ones_like(zz)
    nominal = float(getattr(casing, 'wall_thickness', 0.0)) or float(
        np.asarray(casing.design_thickness(np.zeros(1), np.zeros(1))).reshape(-1)[0])
    from .design import thickness_at
    t = thickness_at(casing, tt.reshape(-1), zz.reshape(-1)).reshape(zz.shape)
    r_design = r_in + (r_out - r_in) * t / nominal
    verts = []
    for r in (r_design, r_in):
        verts.append(np.column_stack([(r * np.cos(tt)).reshape(-1),
                                      (r * np.sin(tt)).reshape(-1), zz.reshape(-1)]))
    vertices = np.vstack(verts)
    per = nr * nc

    def vid(wall: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return wall * per + i * nc + np.mod(j, nc)

    i, j = np.meshgrid(np.arange(nr - 1), np.arange(nc), indexing='ij')
    i, j = i.reshape(-1), j.reshape(-1)
    faces = []
    for wall in (0, 1):
        a, b = vid(wall, i, j), vid(wall, i, j + 1)
        c, d = vid(wall, i + 1, j + 1), vid(wall, i + 1, j)
        quad = [np.column_stack([a, b, c]), np.column_stack([a, c, d])]
        faces += quad if wall == 0 else [q[:, ::-1] for q in quad]
    j = np.arange(nc)
    for row, up in ((0, False), (nr - 1, True)):
        a, b = vid(0, row, j), vid(0, row, j + 1)
        c, d = vid(1, row, j + 1), vid(1, row, j)
        quad = [np.column_stack([a, b, c]), np.column_stack([a, c, d])]
        faces += quad if up else [q[:, ::-1] for q in quad]
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.vstack(faces), process=False)
    wall = np.repeat(np.array([OUTER, INNER], dtype=np.int8), per)
    row_of = np.tile(np.repeat(rows, nc), 2)
    col_of = np.tile(np.tile(cols, nr), 2)
    return mesh, wall, row_of, col_of, stride


def heat_maps(report: Any, max_vertices: int = MAX_VERTICES) -> Optional[HeatMaps]:
    """Heat maps of a :class:`casescan_bringup.core.report.SessionReport`.

    :param max_vertices: vertex budget of the mesh (see :func:`wall_grid_mesh`).
    :returns: the heat maps, or None when the report has no wall coverage.
    """
    if not report.walls:
        return None
    wall0 = next(iter(report.walls.values()))
    mesh, wall, row, col, stride = wall_grid_mesh(report.casing, wall0.theta_edges,
                                                  wall0.z_edges, max_vertices)
    coverage = np.full(len(wall), np.nan)
    for surface, cov in report.walls.items():
        on = wall == (OUTER if surface == 'outer' else INNER)
        coverage[on] = cov.grid[row[on], col[on]]
    deviation = np.full(len(wall), np.nan)
    limit = 1e-6
    tmap = report.thickness
    if tmap is not None:
        deviation = tmap.deviation[row, col]
        stats = (report.summary.get('thickness') or {}).get('all_cells') or {}
        limit = nice_limit(stats.get('p95_abs_m'))
    cell = float(report.summary['parameters']['cell_m'])
    return HeatMaps(mesh=mesh, wall=wall, coverage=coverage, deviation=deviation,
                    deviation_limit=limit, spacing=cell * stride)


def coloured_mesh(mesh: trimesh.Trimesh, rgb: np.ndarray) -> trimesh.Trimesh:
    """Return a copy of ``mesh`` with vertex colours ``rgb`` ((V, 3) uint8, opaque)."""
    out = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, process=False)
    out.visual = trimesh.visual.ColorVisuals(
        out, vertex_colors=np.column_stack([rgb, np.full(len(rgb), 255, np.uint8)]))
    return out


def write_heat_maps(heat: HeatMaps, out_dir: Path) -> dict[str, Path]:
    """Write ``coverage_heatmap.ply/.glb`` and ``thickness_heatmap.ply/.glb`` (when measured).

    :returns: name -> path of the files written.
    """
    out = Path(out_dir)
    files: dict[str, Path] = {}
    maps = [('coverage', heat.coverage_rgb)]
    if np.isfinite(heat.deviation).any():
        maps.append(('thickness', heat.deviation_rgb))
    for name, rgb in maps:
        mesh = coloured_mesh(heat.mesh, rgb)
        ply = out / f'{name}_heatmap.ply'
        ply.write_bytes(mesh.export(file_type='ply'))
        files[f'{name}_heatmap_ply'] = ply
        scene = trimesh.Scene()
        scene.add_geometry(mesh, node_name=f'{name}_heatmap', geom_name=f'{name}_heatmap',
                           transform=Z_UP_TO_Y_UP)
        glb = out / f'{name}_heatmap.glb'
        glb.write_bytes(scene.export(file_type='glb'))
        files[f'{name}_heatmap_glb'] = glb
    return files
