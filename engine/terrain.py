"""Terrain on a regular grid: bilinear Z, gradient and second derivatives at any point.

The grid is stored south-up (row 0 = smallest y) with cell centres at
``x0 + i dx``, ``y0 + j dy``. Gradients and the Hessian are central differences on the
grid, then bilinearly interpolated, so they are continuous across cells. Generated
terrains (``plane``, ``incline_to_flat``, ``flume``, ``channel``) descend toward +x with
x = 0 at the top; in 1D the grid has a single row at y = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit


def _derivatives(z: np.ndarray, dx: float, dy: float, full: tuple[bool, bool] | None = None):
    """(z, zx, zy, zxx, zxy, zyy) of a grid by ``np.gradient``. ``full``: whether the whole grid
    has more than one row and more than one column (a window of a grid may have fewer)."""
    has_y, has_x = full if full is not None else (z.shape[0] > 1, z.shape[1] > 1)
    has_y = has_y and z.shape[0] > 1
    has_x = has_x and z.shape[1] > 1
    zx = np.gradient(z, dx, axis=1) if has_x else np.zeros_like(z)
    zy = np.gradient(z, dy, axis=0) if has_y else np.zeros_like(z)
    zxx = np.gradient(zx, dx, axis=1) if has_x else np.zeros_like(z)
    zxy = np.gradient(zx, dy, axis=0) if has_y else np.zeros_like(z)
    zyy = np.gradient(zy, dy, axis=0) if has_y else np.zeros_like(z)
    return z, zx, zy, zxx, zxy, zyy


@dataclass
class Terrain:
    z: np.ndarray  # (ny, nx) elevation (m), south-up
    x0: float  # x of the centre of column 0
    y0: float  # y of the centre of row 0
    dx: float
    dy: float
    crs: str | None = None
    walls: list = field(default_factory=list)  # [(x0, y0, x1, y1)] generated side/end walls
    derivs: np.ndarray | None = None  # (6, ny, nx): z, zx, zy, zxx, zxy, zyy
    nodata_mask: np.ndarray | None = None  # (ny, nx) True where the DTM had no data

    def __post_init__(self):
        self.z = np.ascontiguousarray(self.z, dtype=np.float64)
        self.update_derivatives()

    @property
    def shape(self):
        return self.z.shape

    def update_derivatives(self, rows: tuple[int, int] | None = None, cols: tuple[int, int] | None = None):
        """``derivs`` from ``z``: central differences inside, one-sided at the edges (``np.gradient``).

        ``rows``, ``cols``: the inclusive index ranges of the cells whose ``z`` changed since the
        last update (entrainment lowers a few cells a step). Only the derivatives those cells
        reach are recomputed, the second ones reaching two cells: the gradients are taken over
        the changed block padded by four cells and their values two cells in copied back, the
        same numbers a full update gives (the same differences of the same values)."""
        z = self.z
        ny, nx = z.shape
        if self.derivs is None or rows is None or cols is None:
            self.derivs = np.ascontiguousarray(np.stack(_derivatives(z, self.dx, self.dy)))
            return
        r0, r1 = max(rows[0] - 4, 0), min(rows[1] + 4, ny - 1)
        c0, c1 = max(cols[0] - 4, 0), min(cols[1] + 4, nx - 1)
        win = _derivatives(z[r0:r1 + 1, c0:c1 + 1], self.dx, self.dy, full=(ny > 1, nx > 1))
        a0, a1 = max(rows[0] - 2, 0), min(rows[1] + 2, ny - 1)
        b0, b1 = max(cols[0] - 2, 0), min(cols[1] + 2, nx - 1)
        for k, d in enumerate(win):
            self.derivs[k, a0:a1 + 1, b0:b1 + 1] = d[a0 - r0:a1 - r0 + 1, b0 - c0:b1 - c0 + 1]

    def extent(self):
        ny, nx = self.z.shape
        return (self.x0 - 0.5 * self.dx, self.x0 + (nx - 0.5) * self.dx,
                self.y0 - 0.5 * self.dy, self.y0 + (ny - 0.5) * self.dy)

    def cell_centres(self):
        ny, nx = self.z.shape
        return self.x0 + self.dx * np.arange(nx), self.y0 + self.dy * np.arange(ny)

    def sample(self, x: np.ndarray) -> np.ndarray:
        """(N, 6) z, zx, zy, zxx, zxy, zyy at positions x (N, 2)."""
        out = np.empty((x.shape[0], 6))
        sample_many(self.derivs, self.x0, self.y0, self.dx, self.dy, x, out)
        return out

    def nearest_cell(self, x: np.ndarray):
        ny, nx = self.z.shape
        ix = np.clip(np.rint((x[:, 0] - self.x0) / self.dx).astype(np.int64), 0, nx - 1)
        iy = np.clip(np.rint((x[:, 1] - self.y0) / self.dy).astype(np.int64), 0, ny - 1) if ny > 1 \
            else np.zeros(x.shape[0], np.int64)
        return ix, iy


@njit(cache=True, inline="always")
def sample_point(d, x0, y0, dx, dy, px, py, out):
    """Bilinear interpolation of the 6 derivative grids at (px, py) into out[0:6]."""
    ny = d.shape[1]
    nx = d.shape[2]
    fx = (px - x0) / dx
    fy = (py - y0) / dy if ny > 1 else 0.0
    ix = int(math.floor(fx))
    iy = int(math.floor(fy))
    if ix < 0:
        ix, tx = 0, 0.0
    elif ix >= nx - 1:
        ix, tx = max(nx - 2, 0), 1.0 if nx > 1 else 0.0
    else:
        tx = fx - ix
    if ny == 1:
        iy, ty = 0, 0.0
    elif iy < 0:
        iy, ty = 0, 0.0
    elif iy >= ny - 1:
        iy, ty = ny - 2, 1.0
    else:
        ty = fy - iy
    ix1 = min(ix + 1, nx - 1)
    iy1 = min(iy + 1, ny - 1)
    for k in range(6):
        a = d[k, iy, ix] * (1 - tx) + d[k, iy, ix1] * tx
        b = d[k, iy1, ix] * (1 - tx) + d[k, iy1, ix1] * tx
        out[k] = a * (1 - ty) + b * ty


@njit(cache=True, nogil=True)
def sample_many(d, x0, y0, dx, dy, x, out):
    tmp = np.empty(6)
    for i in range(x.shape[0]):
        sample_point(d, x0, y0, dx, dy, x[i, 0], x[i, 1], tmp)
        for k in range(6):
            out[i, k] = tmp[k]


# --------------------------------------------------------------------------- generators
def _profile_incline_to_flat(xs, slope_deg, length, radius):
    """Elevation along x of an incline (plan length ``length``) joined to a flat by a circular arc."""
    th = math.radians(slope_deg)
    s = math.tan(th)
    z = np.empty_like(xs)
    # Arc tangent to both lines: plan half-extent of the arc around x = length.
    xa, xb = length - radius * math.tan(th / 2) * math.cos(th), length + radius * math.tan(th / 2)
    if radius <= 0:
        xa = xb = length
    for k, x in enumerate(xs):
        if x <= xa:
            z[k] = s * (length - x)
        elif x >= xb:
            z[k] = 0.0
        else:
            # circle centre at (xb, R) above the flat, tangent at xb
            dxc = x - xb
            z[k] = radius - math.sqrt(max(radius * radius - dxc * dxc, 0.0))
    return z


def generate(t, dim: int) -> Terrain:
    """A generated terrain from the ``[terrain]`` section ``t`` (engine.config.TerrainSection)."""
    cell = t.cell
    walls: list[tuple[float, float, float, float]] = []
    if t.kind == "flume":
        total = sum(s.length for s in t.segments)
        width = max(s.width for s in t.segments)
    elif t.kind == "incline_to_flat":
        total = t.length + t.flat_length
        width = t.width
    else:
        total = t.length
        width = t.width
    total += t.margin
    nx = int(math.ceil(total / cell)) + 1
    xs = np.arange(nx) * cell
    if t.kind == "plane":
        prof = math.tan(math.radians(t.slope_deg)) * (total - xs)
    elif t.kind == "incline_to_flat":
        prof = _profile_incline_to_flat(xs, t.slope_deg, t.length, t.transition_radius)
    elif t.kind == "flume":
        knots_x = [0.0]
        for s in t.segments:
            knots_x.append(knots_x[-1] + s.length)
        drops = [math.tan(math.radians(s.slope_deg)) * s.length for s in t.segments]
        knots_z = [sum(drops)]
        for d in drops:
            knots_z.append(knots_z[-1] - d)
        prof = np.interp(xs, knots_x, knots_z)
    elif t.kind == "channel":
        prof = math.tan(math.radians(t.slope_deg)) * (total - xs)
    else:  # pragma: no cover
        raise ValueError(t.kind)
    if dim == 1:
        z = prof[None, :]
        ter = Terrain(z, 0.0, 0.0, cell, width, t.crs)
        if t.end_walls:
            walls += [(0.0, -1e9, 0.0, 1e9), (total, -1e9, total, 1e9)]
        ter.walls = walls
        return ter
    ny = int(math.ceil(width / cell)) + 1
    ys = -0.5 * (ny - 1) * cell + np.arange(ny) * cell
    z = np.repeat(prof[None, :], ny, axis=0)
    if t.kind == "channel":
        # a V-shaped cut of depth channel_depth and width channel_width along y = 0
        half = 0.5 * t.channel_width
        cut = np.clip(1.0 - np.abs(ys) / half, 0.0, None) * t.channel_depth
        z = z - cut[:, None]
    side = t.side_walls if t.side_walls is not None else (t.kind == "flume")
    if side:
        if t.kind == "flume":
            x = 0.0
            prev = None
            for s in t.segments:
                hw = 0.5 * s.width
                walls += [(x, hw, x + s.length, hw), (x, -hw, x + s.length, -hw)]
                if prev is not None and abs(prev - hw) > 1e-12:
                    walls += [(x, prev, x, hw), (x, -prev, x, -hw)]
                prev = hw
                x += s.length
        else:
            hw = 0.5 * width
            walls += [(0.0, hw, total, hw), (0.0, -hw, total, -hw)]
    if t.end_walls:
        hw = 0.5 * width
        walls += [(0.0, -hw, 0.0, hw), (total, -hw, total, hw)]
    ter = Terrain(z, 0.0, float(ys[0]), cell, cell, t.crs)
    ter.walls = walls
    return ter
