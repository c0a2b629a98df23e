"""The scene of a run: terrain, released nodes, zones and walls, validated.

Builds, from a validated ``Scenario``, everything the solver needs, and raises
``ScenarioError`` / ``InputRasterError`` naming the field on inconsistent input (a
release outside the DTM or over nodata, a spacing larger than the release, ...).
Release thickness is given normal to the bed; the nodes carry the vertical depth
``H = h / cos(theta)`` and the volume ``vol = spacing^dim H``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine import gis, start_numba
from engine.config import Box, Scenario, VectorSource, material_warnings, pore_start_warnings
from engine.errors import InputRasterError, ScenarioError
from engine.terrain import Terrain, generate


@dataclass
class Scene:
    terrain: Terrain
    x: np.ndarray  # (N, 2) node positions
    h0: np.ndarray  # (N,) normal release thickness at the nodes
    H0: np.ndarray  # (N,) vertical depth
    vol: np.ndarray  # (N,) volumes
    spacing: float
    walls: np.ndarray  # (nw, 4)
    drained: np.ndarray | None  # (ny, nx) int8 permeable zone
    erodible: np.ndarray | None  # (ny, nx) erodible depth (m)
    origin: tuple[float, float]
    release_grid: np.ndarray  # (ny, nx) release thickness on the grid (normal, m)
    warnings: list = field(default_factory=list)  # messages for the run's summary
    observed: object | None = None  # engine.scores.Observation of [observed], on the DTM grid
    path: np.ndarray | None = None  # (n, 2) vertices of report.path in the DTM's CRS
    inputs: list = field(default_factory=list)  # (kind, key, file) of each input file read, once each
    zones: np.ndarray | None = None  # (ny, nx) int64 zone ids of report.zones (0 outside every zone)

    @property
    def n(self):
        return self.x.shape[0]


def load_terrain(scn: Scenario, base: Path | None, reader: gis.InputReader | None = None) -> Terrain:
    t = scn.terrain
    dim = scn.scenario.dimension
    if t.dtm is not None:
        reader = reader or gis.InputReader(base, [])
        ter = reader.dtm(t.dtm, t.crs)
        if dim == 1:
            # a profile: the row through the middle of the DTM
            ny = ter.z.shape[0]
            j = ny // 2
            ter = Terrain(ter.z[j:j + 1].copy(), ter.x0, ter.y0 + j * ter.dy, ter.dx, ter.dy, ter.crs)
        return ter
    return generate(t, dim)


def _boxes_grid(boxes: list[Box], ter: Terrain, dim: int) -> np.ndarray:
    xs, ys = ter.cell_centres()
    X, Y = np.meshgrid(xs, ys)
    g = np.zeros(ter.z.shape)
    for b in boxes:
        m = (X >= b.x[0]) & (X <= b.x[1])
        if dim == 2:
            m &= (Y >= b.y[0]) & (Y <= b.y[1])
        g[m] = b.thickness
    return g


def _release_profile(box, x: np.ndarray) -> np.ndarray:
    """Thickness (m, normal to the bed) of a release box at plan positions ``x``: the box's
    thickness inside, ramping linearly to 0 at its x-ends over ``box.taper`` (a trapezoid along
    x, thesis 5.3.4 ii); 0 outside."""
    x = np.asarray(x, dtype=np.float64)
    f = np.where((x >= box.x[0]) & (x <= box.x[1]), 1.0, 0.0)
    a, b = box.taper
    if a > 0:
        f = np.minimum(f, np.clip((x - box.x[0]) / a, 0.0, 1.0))
    if b > 0:
        f = np.minimum(f, np.clip((box.x[1] - x) / b, 0.0, 1.0))
    return box.thickness * f


def _zone(value, ter: Terrain, reader: gis.InputReader, field: str, dim: int) -> np.ndarray | None:
    if value is None:
        return None
    if isinstance(value, (int, float)):
        if not np.isfinite(value):
            raise ScenarioError("must be a finite number", field=field)
        return np.full(ter.z.shape, float(value))  # uniform over the DTM
    if isinstance(value, VectorSource) or (isinstance(value, str) and gis.is_vector(value)):
        attr = "depth" if field == "zones.erodible_depth" else None
        g = reader.zone(value, ter, field, attr, positive=field != "zones.erodible_depth")
        if not (g != 0).any():
            raise InputRasterError("the zone's polygons do not overlap the DTM", field=field)
    elif isinstance(value, str):
        g = reader.zone(value, ter, field, None, positive=True)
        if not (g != 0).any():
            raise InputRasterError("the zone raster does not overlap the DTM (or is all zero)", field=field)
    else:
        g = _boxes_grid(value, ter, dim)
        x0, x1, y0, y1 = ter.extent()
        for k, b in enumerate(value):
            if b.x[1] < x0 or b.x[0] > x1 or (dim == 2 and (b.y[1] < y0 or b.y[0] > y1)):
                raise ScenarioError("zone lies outside the DTM", field=f"{field}.{k}")
    return g


def build_scene(scn: Scenario, base: Path | str | None, count_only: bool = False,
                particle_limit: tuple[int, str] | None = None) -> Scene:
    """``particle_limit``: (count, name) of a deployment's limit; a spacing whose particle count,
    estimated from the release area, exceeds it is refused before any particle is made."""
    start_numba()  # before the first kernel (terrain.sample): cached kernels load without the compiler registries
    base = Path(base) if base is not None else None
    dim = scn.scenario.dimension
    warnings: list[str] = material_warnings(scn) + pore_start_warnings(scn)
    # every input file is read through this one reader, once (engine.gis.InputReader)
    reader = gis.InputReader(base, warnings)
    ter = load_terrain(scn, base, reader)
    if isinstance(scn.zones.obstacles, (str, VectorSource)):
        if dim != 2:
            raise ScenarioError("obstacles from a vector file need scenario.dimension = 2", field="zones.obstacles")
        ter.z = ter.z + reader.zone(scn.zones.obstacles, ter, "zones.obstacles", "height", positive=True)
        ter.update_derivatives()
    elif scn.zones.obstacles:
        x0, x1, y0, y1 = ter.extent()
        for k, b in enumerate(scn.zones.obstacles):
            if b.x[1] < x0 or b.x[0] > x1 or (dim == 2 and (b.y[1] < y0 or b.y[0] > y1)):
                raise ScenarioError("obstacle lies outside the DTM", field=f"zones.obstacles.{k}")
            if not b.thickness > 0:
                raise ScenarioError("obstacle height (thickness) must be > 0", field=f"zones.obstacles.{k}.thickness")
        ter.z = ter.z + _boxes_grid(scn.zones.obstacles, ter, dim)
        ter.update_derivatives()
    r = scn.release
    # --- release thickness
    clip = None  # what the DTM's extent leaves out of a release file
    if r.box is not None:
        b = r.box
        x0, x1, y0, y1 = ter.extent()
        if b.x[0] < x0 - 1e-9 or b.x[1] > x1 + 1e-9 or (dim == 2 and (b.y[0] < y0 - 1e-9 or b.y[1] > y1 + 1e-9)):
            if b.x[1] <= x0 or b.x[0] >= x1 or (dim == 2 and (b.y[1] <= y0 or b.y[0] >= y1)):
                raise ScenarioError("the release box lies outside the DTM", field="release.box")
            raise ScenarioError("the release box extends beyond the DTM", field="release.box")
        rel_grid = _boxes_grid([b], ter, dim)
        rel_key = "release.box"
        if b.taper != (0.0, 0.0):
            xs_c, _ = ter.cell_centres()
            rel_grid = np.where(rel_grid > 0, _release_profile(b, xs_c)[None, :], 0.0)
    else:
        rel_grid, clip, rel_key = reader.release(r, ter)
        if rel_key == "release.raster" and not np.isfinite(rel_grid).all():
            raise InputRasterError("release thickness not finite", field="release.raster")
        if rel_key == "release.raster" and (rel_grid < 0).any():
            raise InputRasterError("negative release thickness", field="release.raster")
    if r.box is None and not (rel_grid > 0).any():
        raise InputRasterError("the release lies outside the DTM (no cell with thickness > 0)", field=rel_key)
    cell_a = ter.dx * (ter.dy if dim == 2 else 1.0)
    # a profile (1D) reads one row of a release file: what lies beside the row is not lost
    lost = _Lost(clip if dim == 2 else None, float(rel_grid.sum() * cell_a))
    if r.box is None and ter.nodata_mask is not None and (ter.nodata_mask & (rel_grid > 0)).any():
        under = ter.nodata_mask & (rel_grid > 0)
        lost.add_cells(ter, under, rel_grid, cell_a, "over the DTM's nodata cells")
        rel_grid = np.where(under, 0.0, rel_grid)
        if not (rel_grid > 0).any():
            raise InputRasterError("the DTM has nodata under the whole release", field="terrain.dtm")
    # --- node lattice
    nres = scn.numerics.resolved(dim)
    if r.box is not None:
        bx = r.box.x
        by = r.box.y if dim == 2 else (0.0, 0.0)
        if dim == 2:
            _, _, ty0, ty1 = ter.extent()
            by = (max(by[0], ty0), min(by[1], ty1))
        ext_x = bx[1] - bx[0]
        ext_y = by[1] - by[0]
        area = ext_x * (ext_y if dim == 2 else 1.0)
    else:
        ys_i, xs_i = np.nonzero(rel_grid > 0)
        cx, cy = ter.cell_centres()
        bx = (cx[xs_i].min() - 0.5 * ter.dx, cx[xs_i].max() + 0.5 * ter.dx)
        by = (cy[ys_i].min() - 0.5 * ter.dy, cy[ys_i].max() + 0.5 * ter.dy) if dim == 2 else (0.0, 0.0)
        ext_x = bx[1] - bx[0]
        ext_y = by[1] - by[0]
        area = len(xs_i) * ter.dx * (ter.dy if dim == 2 else 1.0)
    small = min(ext_x, ext_y) if dim == 2 else ext_x
    thick = float(r.box.thickness) if r.box is not None else float(rel_grid.max())
    s, sp_warnings = _spacing(scn, nres, ter, dim, area, small, particle_limit, thick)
    warnings.extend(sp_warnings)
    if s > small:
        raise ScenarioError(f"spacing {s:g} m is larger than the release ({small:g} m across)",
                            field="numerics.spacing")
    nx_ = max(1, int(round(ext_x / s)))
    px = bx[0] + (np.arange(nx_) + 0.5) * (ext_x / nx_)
    sx = ext_x / nx_
    if dim == 2:
        ny_ = max(1, int(round(ext_y / s)))
        py = by[0] + (np.arange(ny_) + 0.5) * (ext_y / ny_)
        sy = ext_y / ny_
        PX, PY = np.meshgrid(px, py)
        x = np.column_stack([PX.ravel(), PY.ravel()])
        cell_area = sx * sy
    else:
        x = np.column_stack([px, np.zeros_like(px)])
        cell_area = sx
    if r.box is not None:
        h0 = _release_profile(r.box, x[:, 0]) if r.box.taper != (0.0, 0.0) else np.full(x.shape[0], r.box.thickness)
    else:
        # each node takes the mean thickness over its lattice cell (sx by sy): the nodes hold the
        # grid's volume and its centre of mass (no nearest-cell rounding, whose ties on cell edges
        # all break one way)
        h0 = lattice_mean(rel_grid, ter, bx, by, len(px), len(py) if dim == 2 else 1)
    if ter.nodata_mask is not None:
        ix, iy = ter.nearest_cell(x)
        on_hole = ter.nodata_mask[iy, ix] & (h0 > 0)
        if on_hole.any():  # a node over a nodata cell would leave at once: its volume is lost
            lost.add_nodes(x[on_hole], h0[on_hole] * cell_area, cell_area, "over the DTM's nodata cells")
            h0 = np.where(on_hole, 0.0, h0)
    keep = h0 > 0
    x, h0 = x[keep], h0[keep]
    lost.check(r, rel_key, warnings)
    if x.shape[0] == 0:
        raise ScenarioError("no node falls inside the release; reduce numerics.spacing", field="numerics.spacing")
    d = ter.sample(x)
    cos = 1.0 / np.sqrt(1.0 + d[:, 1] ** 2 + d[:, 2] ** 2)
    H0 = h0 / cos
    vol = cell_area * H0
    warnings.extend(_magnitude_warnings(max(float(h0.max()), float(rel_grid.max())), vol, dim, rel_key))
    # --- zones and walls
    z = scn.zones
    drained = _zone(z.permeable, ter, reader, "zones.permeable", dim)
    if drained is not None:
        drained = (drained > 0).astype(np.int8)
    erod = _zone(z.erodible_depth, ter, reader, "zones.erodible_depth", dim)
    if erod is not None and not np.isfinite(erod).all():
        raise InputRasterError("erodible depth not finite", field="zones.erodible_depth")
    if erod is not None and (erod < 0).any():
        raise InputRasterError("negative erodible depth", field="zones.erodible_depth")
    walls = list(ter.walls)
    if isinstance(z.walls, (str, VectorSource)):
        if dim != 2:
            raise ScenarioError("walls from a vector file need scenario.dimension = 2", field="zones.walls")
        walls.extend(reader.walls(z.walls, ter))
    for w in (z.walls if isinstance(z.walls, list) else []):
        if dim == 1:
            walls.append((w.start[0], -1e9, w.start[0], 1e9))
        else:
            walls.append((*w.start, *w.end))
    walls_a = np.array(walls, dtype=np.float64).reshape(-1, 4)
    # --- runout origin: the downslope edge of the release
    if scn.report.runout_origin is not None:
        origin = tuple(scn.report.runout_origin)
    elif scn.terrain.kind is not None:
        origin = (float(x[:, 0].max() + 0.5 * sx), float(x[:, 1].mean()))
    else:
        k = int(np.argmin(d[:, 0]))
        origin = (float(x[k, 0]), float(x[k, 1]))
    line = None
    if scn.report.path is not None:
        line = reader.line(scn.report.path, ter, "report.path")
    observed = None
    if scn.observed is not None:
        observed = reader.observed(scn.observed, ter, scn.report.front_threshold,
                                   (line, 2.0 * scn.report.path_buffer) if line is not None else None)
    zones = reader.zone_ids(scn.report.zones, ter) if scn.report.zones is not None else None
    return Scene(ter, x, h0, H0, vol, s, walls_a, drained, erod, origin, rel_grid, warnings, observed, line,
                 reader.reads, zones)


# beyond what debris flows and snow avalanches reach: a release this thick or this large is
# more likely a unit slip (cm for m, a thickness raster in dm) than an event
MAX_PLAUSIBLE_THICKNESS = 30.0  # m
MAX_PLAUSIBLE_VOLUME = 1.0e8  # m3


def _magnitude_warnings(h_max: float, vol: np.ndarray, dim: int, key: str) -> list[str]:
    """A release thicker (its grid's or its nodes' largest normal thickness, m) or larger than
    flows reach: warned, not refused."""
    out = []
    if h_max > MAX_PLAUSIBLE_THICKNESS:
        out.append(f"{key}: the release is up to {h_max:.4g} m thick, above the {MAX_PLAUSIBLE_THICKNESS:g} m "
                   "that debris flows and avalanches reach: check its thickness and units")
    if dim == 2 and vol.sum() > MAX_PLAUSIBLE_VOLUME:
        out.append(f"{key}: the release holds {vol.sum():.4g} m3, above the {MAX_PLAUSIBLE_VOLUME:.0e} m3 that "
                   "debris flows and avalanches reach: check its thickness, units and extent")
    return out


def lattice_mean(grid: np.ndarray, ter: Terrain, bx, by, nx_: int, ny_: int) -> np.ndarray:
    """The mean of ``grid`` (piecewise constant on the terrain's cells) over each cell of the
    node lattice that divides [bx] x [by] in nx_ by ny_ equal cells, node order of the lattice
    (rows of y, then x; one row in 1D). The lattice's cells tile the box, so the nodes' sum of
    mean x lattice-cell area is the grid's sum over the box x cell area, exactly."""
    ny, nx = grid.shape

    def weights(lo, hi, n, c0, d, ncell):
        edges = lo + (hi - lo) * np.arange(n + 1) / n
        j0 = max(int(np.floor((lo - c0) / d)), 0)
        j1 = min(int(np.ceil((hi - c0) / d)), ncell)
        ce = c0 + d * np.arange(j0, j1 + 1)
        ov = np.minimum(edges[1:, None], ce[None, 1:]) - np.maximum(edges[:-1, None], ce[None, :-1])
        ov = np.where(ov > 1e-9 * d, ov, 0.0)
        return ov / ((hi - lo) / n), j0, j1

    wx, i0, i1 = weights(bx[0], bx[1], nx_, ter.x0 - 0.5 * ter.dx, ter.dx, nx)
    if ny == 1 or ny_ == 1 and by[0] == by[1]:
        return wx @ grid[0, i0:i1]
    wy, k0, k1 = weights(by[0], by[1], ny_, ter.y0 - 0.5 * ter.dy, ter.dy, ny)
    return (wy @ grid[k0:k1, i0:i1] @ wx.T).ravel()


class _Lost:
    """The part of a release the DTM leaves out (outside its extent, over its nodata cells):
    warned with its area, volume and bounding box; refused above ``release.max_clipped_fraction``
    of the release's volume (thickness x plan area)."""

    def __init__(self, clip: dict | None, grid_volume: float):
        self.volume = clip["volume"] if clip is not None else grid_volume
        self.parts: list[tuple[str, float, float, tuple]] = []
        if clip is not None and clip["lost_volume"] > 0:
            self.parts.append(("outside the DTM", clip["lost_area"], clip["lost_volume"], clip["lost_bbox"]))

    def add_cells(self, ter: Terrain, mask: np.ndarray, grid: np.ndarray, cell_a: float, where: str) -> None:
        iy, ix = np.nonzero(mask)
        xs, ys = ter.cell_centres()
        bbox = (xs[ix].min() - 0.5 * ter.dx, ys[iy].min() - 0.5 * ter.dy,
                xs[ix].max() + 0.5 * ter.dx, ys[iy].max() + 0.5 * ter.dy)
        self.parts.append((where, float(mask.sum() * cell_a), float(grid[mask].sum() * cell_a), bbox))

    def add_nodes(self, x: np.ndarray, vols: np.ndarray, node_area: float, where: str) -> None:
        """Nodes dropped, each with its lattice cell's area and its thickness x that area."""
        r = 0.5 * math.sqrt(node_area)
        bbox = (x[:, 0].min() - r, x[:, 1].min() - r, x[:, 0].max() + r, x[:, 1].max() + r)
        for i, (w, a, v, b) in enumerate(self.parts):
            if w == where:  # the same place: one entry
                self.parts[i] = (w, a + len(x) * node_area, v + float(vols.sum()),
                                 (min(b[0], bbox[0]), min(b[1], bbox[1]), max(b[2], bbox[2]), max(b[3], bbox[3])))
                return
        self.parts.append((where, float(len(x) * node_area), float(vols.sum()), bbox))

    def check(self, r, key: str, warnings: list[str]) -> None:
        if not self.parts:
            return
        lost = sum(p[2] for p in self.parts)
        frac = lost / self.volume if self.volume > 0 else 1.0
        text = "; ".join(f"{a:.4g} m2 and {v:.4g} m3 {w}, within x {b[0]:.1f} to {b[2]:.1f}, y {b[1]:.1f} to "
                         f"{b[3]:.1f}" for w, a, v, b in self.parts)
        msg = (f"{100 * frac:.3g} % of the release's volume ({lost:.4g} of {self.volume:.4g} m3, thickness x "
               f"plan area) is left out: {text}")
        if frac > r.max_clipped_fraction:
            raise InputRasterError(f"{msg}; more than release.max_clipped_fraction = {r.max_clipped_fraction:g}: "
                                   "extend the DTM, fill its nodata, or raise release.max_clipped_fraction", field=key)
        warnings.append(f"{key}: {msg}")


def _spacing(scn: Scenario, nres: dict, ter, dim: int, area: float, small: float,
             particle_limit: tuple[int, str] | None = None, thickness: float = 0.0):
    """The initial particle spacing and any warning about it.

    Given: ``numerics.spacing``, or a target count ``numerics.particles``. Else the preset:
    in 2D ``spacing_cells`` x the DTM cell, no coarser than the release's smallest extent
    over ``across`` nodes (a resolution of the scene, not a count); in 1D the release's largest
    ``thickness`` over ``depth_1d`` nodes, no coarser than the release length over ``across``
    nodes and no finer than over ``max_1d``. The count this gives is estimated from the release area before any
    node exists and held to ``numerics.max_particles``: a preset is coarsened to the budget
    (with a warning), a given spacing or count over it is refused."""
    nm = scn.numerics
    budget = nm.max_particles

    def count(sp):
        return area / sp if dim == 1 else area / (sp * sp)

    def for_count(k):
        return area / k if dim == 1 else math.sqrt(area / k)

    if nm.spacing is not None or nres["particles"] is not None:
        key = "numerics.spacing" if nm.spacing is not None else "numerics.particles"
        s = nm.spacing if nm.spacing is not None else for_count(nres["particles"])
        if count(s) > budget * 1.05:
            raise ScenarioError(f"{count(s):.3g} particles (release area {area:.4g} over spacing {s:.4g} m) "
                                f"exceed numerics.max_particles = {budget}", field=key)
        _check_limit(count(s), s, area, particle_limit, key)
        return s, []
    if dim == 1:
        s = min(small / nres["across"], thickness / nres["depth_1d"]) if thickness > 0 else small / nres["across"]
        s = max(s, small / nres["max_1d"])
    else:
        cell = min(ter.dx, ter.dy) if ter.z.shape[0] > 1 else ter.dx
        s = min(nres["spacing_cells"] * cell, small / nres["across"])
    if count(s) > budget:
        s2 = for_count(budget)
        _check_limit(count(s2), s2, area, particle_limit, "numerics.fidelity")
        return s2, [f"numerics.fidelity = {nm.fidelity!r} asks for {count(s):.3g} particles at spacing "
                    f"{s:.4g} m, over numerics.max_particles = {budget}: coarsened to {s2:.4g} m"]
    _check_limit(count(s), s, area, particle_limit, "numerics.fidelity")
    return s, []


def _check_limit(n: float, s: float, area: float, limit: tuple[int, str] | None, key: str) -> None:
    """Refuse an estimated count over a deployment's limit (5 % slack: the lattice is rounded)."""
    if limit is not None and n > limit[0] * 1.05:
        raise ScenarioError(f"the release gives about {n:.3g} particles (area {area:.4g} over spacing {s:.4g} m), "
                            f"above the limit {limit[1]} = {limit[0]}", field=key)
