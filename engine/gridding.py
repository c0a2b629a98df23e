"""Nodes -> DTM raster: the gridding of every output grid and of the peak rasters.

Each active node j is spread over the cells within its kernel support (a scatter): the
vertical depth at a cell centre x_c is ``H(x_c) = s sum_j M_j W(|x_c - x_j|, b_j)``
(M_j the node's volume, s the kernel's lattice normalization, eq. 4.14 for W), the normal
depth ``h = H cos(theta)``, and speed, basal excess pore pressure and relative pore pressure
are the volume-weighted averages ``sum_j M_j W q_j / sum_j M_j W`` (the pore pressures over
the solid nodes only in a two-phase run).

The gridding length b_j is not the node's smoothing length alone. Where the flow thins, the
nodes drift apart farther than their (capped) smoothing lengths reach, and a gridding with
h_sm leaves isolated wet cells and dry holes in a footprint that is continuous. So

    b_j = max(h_sm,j , k_h d_j , dx)

with d_j the local node spacing, measured as the distance to the k-th nearest active node,
k the number of nearest neighbours a node on the straight edge of a regular lattice has
(1 in 1D, the end of a chain; 3 in 2D, the side of a square lattice: so the edge of a
sheet is not widened, and in a sheet stretched in one direction the 3rd nearest lies at the
larger spacing), counted among the nodes of the node's own phase (a two-phase run's solid and
fluid nodes start at the same places: counted together, a node's coincident partner and the
partners of its nearer neighbours put the 3rd nearest at the smaller spacing of a stretched
sheet, and the deposit had dry cells enclosed by wet ones), k_h the smoothing factor (h_sm / spacing of the
numerics, 1.3 by default) and dx the DTM cell: the support then covers the gap to the
neighbours and is never less than a cell, so a node cannot fall between cell centres and
vanish from the raster. d_j is searched up to ``ISOLATED * max(h_sm,j, dx)``; a node with
fewer neighbours there counts as isolated and is spread over that radius (a stray node's
volume thins out below the depth threshold instead of marking a cell as reached).
Because every node keeps its volume over its support, the raster's volume
``sum_c H_c dx dy`` equals the nodes' volume to the accuracy of the cell quadrature.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from engine import neighbours
from engine.kernels import SUPPORT, norm, w_q

ISOLATED = 4.0  # the spacing search radius, in units of max(h_sm, dx)
NEAREST = {1: 1, 2: 3}  # k: the neighbours of a node on a lattice's straight edge


@njit(cache=True, inline="always")
def _keep_nearest(best, d2):
    """Insert the squared distance d2 into ``best``, the k smallest so far in ascending order."""
    k = best.shape[0]
    if d2 < best[k - 1]:
        m = k - 1
        while m > 0 and best[m - 1] > d2:
            best[m] = best[m - 1]
            m -= 1
        best[m] = d2


@njit(cache=True, inline="always")
def _length(d2_k, hsm_i, factor, floor, rmax):
    """max(hsm_i, factor d_k, floor), d_k = sqrt(d2_k) capped at ``rmax`` (no k-th node: rmax)."""
    d = min(math.sqrt(d2_k), rmax) if d2_k < np.inf else rmax
    return max(hsm_i, factor * d, floor)


@njit(cache=True, nogil=True)
def lengths_from_pairs(hsm, active, group, k, factor, floor, off, cnt, pj, pdx, pdy, sup, out, todo):
    """``grid_lengths`` from the pairs the last depth pass kept (``sph.depth``: node i's pairs at
    ``off[i] : off[i] + cnt[i]``, neighbour ``pj``, ``x_i - x_j`` = ``pdx, pdy``; indices >= n are
    wall ghosts, skipped), where they are exact: they are every active pair closer than
    sup (h_i + h_j) / 2, so every node closer than r_i = sup (h_i + h_min) / 2 (h_min the least
    active h_sm) is among node i's, and a k-th nearest of the same group found within r_i is the
    k-th nearest of all nodes. A node whose k-th nearest is not found so is left to the ring
    search: ``todo[i]`` set; returns how many."""
    n = hsm.shape[0]
    hmin = np.inf
    for i in range(n):
        if active[i] and hsm[i] < hmin:
            hmin = hsm[i]
    best = np.empty(k)
    left = 0
    for i in range(n):
        todo[i] = False
        if not active[i]:
            out[i] = hsm[i]
            continue
        for m in range(k):
            best[m] = np.inf
        for q in range(off[i], off[i] + cnt[i]):
            j = pj[q]
            if j >= n or not active[j] or group[j] != group[i]:
                continue
            d2 = pdx[q] * pdx[q] + pdy[q] * pdy[q]
            _keep_nearest(best, d2)
        r = 0.5 * sup * (hsm[i] + hmin)
        rmax = ISOLATED * max(hsm[i], floor)
        if best[k - 1] < r * r or r >= rmax:
            out[i] = _length(best[k - 1], hsm[i], factor, floor, rmax)
        else:
            todo[i] = True
            left += 1
    return left


@njit(cache=True, nogil=True)
def grid_lengths(x, hsm, active, group, k, factor, floor, start, index, xmin, ymin, size, ncx, ncy, out, todo):
    """out_j = max(hsm_j, factor d_j, floor), d_j the distance to the k-th nearest active
    node of the same ``group`` (the phase: a solid node's spacing is its solid neighbours', not
    the fluid nodes that share its place) (at most ``ISOLATED * max(hsm_j, floor)``), for the
    nodes with ``todo`` set (``active`` ones; the others keep ``out``). Cell list of cell
    ``size``. The ring search stops once the k-th nearest so far is nearer than every node not
    yet seen (the nearest side of the square of cells scanned)."""
    n = x.shape[0]
    best = np.empty(k)
    for i in range(n):
        if not todo[i]:
            continue
        if not active[i]:
            out[i] = hsm[i]
            continue
        rmax = ISOLATED * max(hsm[i], floor)
        for m in range(k):
            best[m] = np.inf
        x_i = x[i, 0]
        y_i = x[i, 1]
        ix = min(max(int((x_i - xmin) / size), 0), ncx - 1)
        iy = min(max(int((y_i - ymin) / size), 0), ncy - 1)
        ring = 0
        while True:
            for cy in range(iy - ring, iy + ring + 1):
                if cy < 0 or cy >= ncy:
                    continue
                edge_y = cy == iy - ring or cy == iy + ring
                step = 1 if edge_y else 2 * ring
                cx = ix - ring
                while cx <= ix + ring:
                    if 0 <= cx < ncx:
                        c = cy * ncx + cx
                        for kk in range(start[c], start[c + 1]):
                            j = index[kk]
                            if j == i or group[j] != group[i]:
                                continue
                            dx = x_i - x[j, 0]
                            dy = y_i - x[j, 1]
                            d2 = dx * dx + dy * dy
                            _keep_nearest(best, d2)
                    if step == 0:
                        break
                    cx += step
            # every node within this distance of node i has been seen: its distance to the
            # nearest side of the square of cells scanned so far (a side at the cell list's
            # edge has no node beyond it)
            reach = np.inf
            if ix - ring > 0:
                reach = min(reach, x_i - (xmin + (ix - ring) * size))
            if ix + ring < ncx - 1:
                reach = min(reach, xmin + (ix + ring + 1) * size - x_i)
            if iy - ring > 0:
                reach = min(reach, y_i - (ymin + (iy - ring) * size))
            if iy + ring < ncy - 1:
                reach = min(reach, ymin + (iy + ring + 1) * size - y_i)
            if best[k - 1] <= reach * reach or reach >= rmax or (ring > ncx and ring > ncy):
                break
            ring += 1
        out[i] = _length(best[k - 1], hsm[i], factor, floor, rmax)


@njit(cache=True, fastmath=True, inline="always")
def _shape(kernel_id, q):
    """The kernel's unnormalized shape f(q) of eq. 4.14 (``kernels.w_q``), written without
    branches for the two splines (``max(., 0)`` per piece, zero beyond the support) so that a
    row of cells vectorizes; the Gaussian through ``w_q``."""
    if kernel_id == 0:
        t2 = max(2.0 - q, 0.0)
        t1 = max(1.0 - q, 0.0)
        return 0.25 * t2 * t2 * t2 - t1 * t1 * t1
    elif kernel_id == 1:
        t3 = max(3.0 - q, 0.0)
        t2 = max(2.0 - q, 0.0)
        t1 = max(1.0 - q, 0.0)
        t3s = t3 * t3
        t2s = t2 * t2
        t1s = t1 * t1
        return t3s * t3s * t3 - 6.0 * t2s * t2s * t2 + 15.0 * t1s * t1s * t1
    return w_q(kernel_id, q)


@njit(cache=True, nogil=True, fastmath=True)
def _row2(a, v, rx0, dx, ry2, inv_b, nrm, s, kernel_id):
    """One row of one node's cells (``a``, ``v``: the row's slices of the sums, from the cell at x
    offset ``rx0`` from the node): a += w, v += w s, w = nrm f(|r| / b). The slices start at 0,
    so that the loop vectorizes (no negative-index wrap)."""
    for k in range(a.shape[0]):
        rx = rx0 + k * dx
        w = nrm * _shape(kernel_id, math.sqrt(rx * rx + ry2) * inv_b)
        a[k] += w
        v[k] += w * s


@njit(cache=True, nogil=True, fastmath=True)
def _row5(a, v, c, d, e, rx0, dx, ry2, inv_b, nrm, s, p, pr, kernel_id):
    """``_row2`` with the pore sums: c += w, d += w p, e += w pr."""
    for k in range(a.shape[0]):
        rx = rx0 + k * dx
        w = nrm * _shape(kernel_id, math.sqrt(rx * rx + ry2) * inv_b)
        a[k] += w
        v[k] += w * s
        c[k] += w
        d[k] += w * p
        e[k] += w * pr


@njit(cache=True, nogil=True)
def scatter(x, vol, b, speed, pb, p_rel, active, pore, kernel_id, dim, x0, y0, dx, dy, tile, mark, tiles,
            n_prev, Wa, Sv, Wp, Sp, Sr, pressures):
    """Clear the tiles of the previous call (``tiles[:n_prev]``, flat indices ``ty * ntx + tx``
    of ``tile`` x ``tile`` cells), then add every active node: Wa = sum vol W, Sv = sum vol W
    speed over all nodes; Wp, Sp, Sr = sum vol W, sum vol W pb, sum vol W p_rel over the nodes
    with ``pore`` set. The tiles a node's support box touches are marked and listed in
    ``tiles``; returns their number. Outside the listed tiles every sum is zero, so the work is
    the cells the supports cover, not the raster or the flow's bounding box. ``pressures``
    False (every node has ``pore`` set and zero pb and p_rel: a one-phase run without pore
    pressure) adds Wa and Sv only: Wp would equal Wa (the same terms in the same order) and
    Sp, Sr stay zero, so the caller reads Wa for Wp (``Gridder``).

    A row of a node's support visits only the cells of its chord of the support disc, and the
    kernel is evaluated without branches (``_shape``), so the row loop vectorizes; the sums are
    those of the plain double loop over the support box to rounding (the same terms in the same
    order; the cells of the box outside the disc add zero)."""
    ny, nx = Wa.shape
    ntx = mark.shape[1]
    clear_tiles(tiles, n_prev, tile, Wa, Sv, Wp, Sp, Sr)
    for k in range(n_prev):
        ty = tiles[k] // ntx
        mark[ty, tiles[k] - ty * ntx] = False
    n = 0
    sup = 2.0 if kernel_id == 0 else 3.0
    inv_dx = 1.0 / dx
    Wa_f = Wa.reshape(-1)  # C-contiguous: flat views, a row's cells one slice
    Sv_f = Sv.reshape(-1)
    Wp_f = Wp.reshape(-1)
    Sp_f = Sp.reshape(-1)
    Sr_f = Sr.reshape(-1)
    for j in range(x.shape[0]):
        if not active[j] or vol[j] <= 0.0:
            continue
        bj = b[j]
        r = sup * bj
        xj = x[j, 0]
        yj = x[j, 1]
        cx0 = max(int(math.ceil((xj - r - x0) / dx)), 0)
        cx1 = min(int(math.floor((xj + r - x0) / dx)), nx - 1)
        if dim == 1:
            cy0 = 0
            cy1 = 0
        else:
            cy0 = max(int(math.ceil((yj - r - y0) / dy)), 0)
            cy1 = min(int(math.floor((yj + r - y0) / dy)), ny - 1)
        if cx1 < cx0 or cy1 < cy0:
            continue
        for ty in range(cy0 // tile, cy1 // tile + 1):
            for tx in range(cx0 // tile, cx1 // tile + 1):
                if not mark[ty, tx]:
                    mark[ty, tx] = True
                    tiles[n] = ty * ntx + tx
                    n += 1
        nrm = vol[j] * norm(kernel_id, bj, dim)
        inv_b = 1.0 / bj
        s = speed[j]
        with_p = pressures and pore[j]
        r2 = r * r
        ux = (xj - x0) * inv_dx  # the node in cell units
        for cy in range(cy0, cy1 + 1):
            ry = 0.0 if dim == 1 else y0 + cy * dy - yj
            ry2 = ry * ry
            half2 = r2 - ry2
            if half2 <= 0.0:
                continue
            half = math.sqrt(half2) * inv_dx
            lo = max(int(math.ceil(ux - half)), cx0)
            hi = min(int(math.floor(ux + half)), cx1)
            if hi < lo:
                continue
            o = cy * nx
            rx0 = x0 + lo * dx - xj
            if with_p:
                _row5(Wa_f[o + lo:o + hi + 1], Sv_f[o + lo:o + hi + 1], Wp_f[o + lo:o + hi + 1],
                      Sp_f[o + lo:o + hi + 1], Sr_f[o + lo:o + hi + 1], rx0, dx, ry2, inv_b, nrm, s, pb[j],
                      p_rel[j], kernel_id)
            else:
                _row2(Wa_f[o + lo:o + hi + 1], Sv_f[o + lo:o + hi + 1], rx0, dx, ry2, inv_b, nrm, s, kernel_id)
    return n


@njit(cache=True, nogil=True)
def update_peaks(tiles, n, tile, Wa, Sv, Wp, Sp, Sr, scale, cos_grid, dry, threshold,
                 max_depth, max_speed, max_pb, max_p_rel, pressures=True):
    """The running maxima over the listed tiles (``scatter``): depth everywhere; speed where the
    depth reaches ``threshold`` (where the flow counts as present); the pore pressures where it
    is wet (depth above ``dry``); ``pressures`` False (``scatter``'s: Wp is Wa, Sp and Sr zero)
    folds their quotients, +0.0, without dividing. Returns the number of cells whose peak depth crossed
    ``threshold`` in this call (from ``<= threshold`` to ``> threshold``): the footprint grows by
    that many, so a caller keeps its count without a pass over the raster."""
    ny, nx = Wa.shape
    ntx = (nx + tile - 1) // tile
    grown = 0
    for k in range(n):
        ty = tiles[k] // ntx
        tx = tiles[k] - ty * ntx
        for iy in range(ty * tile, min((ty + 1) * tile, ny)):
            for ix in range(tx * tile, min((tx + 1) * tile, nx)):
                w = Wa[iy, ix]
                if w <= 0.0:
                    continue
                hn = w * scale * cos_grid[iy, ix]
                if hn > max_depth[iy, ix]:
                    if hn > threshold and not max_depth[iy, ix] > threshold:
                        grown += 1
                    max_depth[iy, ix] = hn
                if hn >= threshold:
                    v = Sv[iy, ix] / w
                    if v > max_speed[iy, ix]:
                        max_speed[iy, ix] = v
                if not pressures:  # Wp is Wa (> 0) and Sp, Sr are zero: both quotients are +0.0
                    if hn > dry:
                        if 0.0 > max_pb[iy, ix]:
                            max_pb[iy, ix] = 0.0
                        if 0.0 > max_p_rel[iy, ix]:
                            max_p_rel[iy, ix] = 0.0
                elif hn > dry and Wp[iy, ix] > 0.0:
                    p = Sp[iy, ix] / Wp[iy, ix]
                    if p > max_pb[iy, ix]:
                        max_pb[iy, ix] = p
                    p = Sr[iy, ix] / Wp[iy, ix]
                    if p > max_p_rel[iy, ix]:
                        max_p_rel[iy, ix] = p
    return grown


@njit(cache=True, nogil=True)
def clear_tiles(tiles, n, tile, a, b, c, d, e):
    """Zero the listed tiles (flat indices, as ``scatter``) of five full-size grids."""
    ny, nx = a.shape
    ntx = (nx + tile - 1) // tile
    for k in range(n):
        ty = tiles[k] // ntx
        tx = tiles[k] - ty * ntx
        for iy in range(ty * tile, min((ty + 1) * tile, ny)):
            for ix in range(tx * tile, min((tx + 1) * tile, nx)):
                a[iy, ix] = 0.0
                b[iy, ix] = 0.0
                c[iy, ix] = 0.0
                d[iy, ix] = 0.0
                e[iy, ix] = 0.0


@njit(cache=True, nogil=True)
def fill_fields(tiles, n, tile, Wa, Sv, Wp, Sp, Sr, scale, cos_grid, dry, depth, speed, pb, p_rel, pore_depth):
    """The cell values of the listed tiles (the module's formulas) into zeroed full-size grids:
    normal depth, volume-weighted speed and pore pressures (zero where the depth is below
    ``dry``), the normal depth of the ``pore`` nodes."""
    ny, nx = Wa.shape
    ntx = (nx + tile - 1) // tile
    for k in range(n):
        ty = tiles[k] // ntx
        tx = tiles[k] - ty * ntx
        for iy in range(ty * tile, min((ty + 1) * tile, ny)):
            for ix in range(tx * tile, min((tx + 1) * tile, nx)):
                w = Wa[iy, ix]
                wp = Wp[iy, ix]
                h = w * scale * cos_grid[iy, ix]
                depth[iy, ix] = h
                pore_depth[iy, ix] = wp * scale * cos_grid[iy, ix]
                if h < dry:
                    continue
                if w > 0.0:
                    speed[iy, ix] = Sv[iy, ix] / w
                if wp > 0.0:
                    pb[iy, ix] = Sp[iy, ix] / wp
                    p_rel[iy, ix] = Sr[iy, ix] / wp


class Gridder:
    """Grids node states onto a terrain's cells (see the module); keeps its sums between
    calls, so gridding every step allocates nothing on the raster's scale. The sums are held in
    tiles of ``TILE`` x ``TILE`` cells: a call clears only the tiles the previous one wrote and
    writes only those the nodes' supports touch (``tiles``), so a step's cost follows the flow's
    area, not the DTM's nor the flow's bounding box."""

    DRY = 1e-4  # m: below this normal depth a cell has no speed or pore pressure
    TILE = 8  # cells: the side of a tile (divides the 128-cell chunks of snapshots.nc)

    def __init__(self, ter, dim: int, kernel_id: int, kernel_scale: float, factor: float,
                 floor: float | None = None):
        """``factor``: k_h; ``floor``: the least gridding length (the cell dx unless given;
        ``factor = floor = 0`` grids with the smoothing lengths alone)."""
        self.ter, self.dim, self.kernel_id = ter, dim, kernel_id
        self.scale, self.factor = kernel_scale, factor
        self.sup = SUPPORT[kernel_id]
        shape = ter.z.shape
        self.Wa, self.Sv, self.Wp, self.Sp, self.Sr = (np.zeros(shape) for _ in range(5))
        self.cos_grid = 1.0 / np.sqrt(1.0 + ter.derivs[1] ** 2 + ter.derivs[2] ** 2)
        self.floor = float(ter.dx) if floor is None else float(floor)
        t = self.TILE
        self._mark = np.zeros(((shape[0] + t - 1) // t, (shape[1] + t - 1) // t), np.bool_)
        self._tiles = np.zeros(self._mark.size, np.int64)
        self.n_tiles = 0  # the tiles the last ``accumulate`` wrote: ``_tiles[:n_tiles]``
        self._b = np.empty(0)  # the gridding lengths, kept between calls
        self._todo = np.empty(0, np.bool_)  # the nodes left to the ring search
        self.n_ring = 0  # how many the last ``lengths`` left to it
        self._pressures = True  # False: the last ``accumulate`` left Wp, Sp, Sr zero, Wp read as Wa
        self._out = None  # the grids of ``fields``, made at its first call
        self._out_tiles = np.zeros(0, np.int64)  # the tiles ``fields`` filled last

    @property
    def tiles(self) -> tuple[int, np.ndarray, np.ndarray]:
        """(tile size, row, column) of the tiles the last ``accumulate`` wrote: outside them
        every grid of ``fields`` is zero."""
        k = self._tiles[:self.n_tiles]
        ty, tx = np.divmod(k, self._mark.shape[1])
        return self.TILE, ty, tx

    def lengths(self, x, hsm, active, group=None, pairs=None) -> np.ndarray:
        """The gridding length b_j of every node (the module's rule); ``group``: the phase of each
        node (bool or int; None: one phase), the spacing d_j measured among its own phase.
        ``pairs``: the pairs the physics' last depth pass kept at these positions, in the same
        node order (``(off, cnt, pj, pdx, pdy, sup)``, ``rhs.Mixture.support_pairs``), read where
        they are exact (``lengths_from_pairs``); the ring search does the rest."""
        if self._b.shape[0] != x.shape[0]:
            self._b = np.empty(x.shape[0])
            self._todo = np.empty(x.shape[0], np.bool_)
        b = self._b
        if not active.any():
            b[:] = hsm
            return b
        size = max(float(hsm[active].max()), self.floor)
        if self.factor == 0.0:
            b[:] = np.maximum(hsm, self.floor)
            return b
        grp = np.zeros(x.shape[0], np.int8) if group is None else np.ascontiguousarray(group, dtype=np.int8)
        todo = self._todo
        k = NEAREST[self.dim]
        if pairs is not None:
            left = lengths_from_pairs(hsm, active, grp, k, self.factor, self.floor, *pairs, b, todo)
            self.n_ring = left
            if left == 0:
                return b
        else:
            todo[:] = True
            self.n_ring = int(active.sum())
        cl = neighbours.build(x, size, active)
        grid_lengths(x, hsm, active, grp, k, self.factor, self.floor, cl.start, cl.index,
                     cl.xmin, cl.ymin, cl.size, cl.ncx, cl.ncy, b, todo)
        return b

    def accumulate(self, x, vol, hsm, speed, pb, p_rel, active, pore, pairs=None, b=None, gact=None,
                   pressures=None) -> bool:
        """Scatter the nodes into the sums; False when no node is active (nothing gridded).
        ``pairs``: as ``lengths``; ``b``: the gridding lengths already made (``lengths`` over
        ``active & (vol > 0)``), so that the scatter needs nothing of the gridder but its sums
        (``Recorder`` runs it beside the time loop); ``gact`` (``active & (vol > 0)``) and
        ``pressures`` (see below) as the caller already has them, else made here."""
        act = active & (vol > 0) if gact is None else gact
        ter = self.ter
        if b is None:
            b = self.lengths(x, hsm, act, pore, pairs) if act.any() else np.zeros(x.shape[0])
        # a one-phase run without pore pressure: the pore sums equal (Wp = Wa) or are zero (Sp, Sr)
        if pressures is None:
            pressures = not (bool(pore.all()) and not pb.any() and not p_rel.any())
        self._pressures = pressures
        self.n_tiles = scatter(x, vol, b, speed, pb, p_rel, act, pore, self.kernel_id, self.dim, ter.x0, ter.y0,
                               ter.dx, ter.dy, self.TILE, self._mark, self._tiles, self.n_tiles,
                               self.Wa, self.Sv, self.Wp, self.Sp, self.Sr, self._pressures)
        return self.n_tiles > 0

    def fields(self) -> dict:
        """The grids of the last ``accumulate`` (full-size south-up arrays, zero outside its
        ``tiles``): ``depth`` (normal), ``speed``, ``basal_excess_pore_pressure``, ``p_rel`` and
        ``pore_depth`` (the normal depth of the nodes with ``pore`` set: the solid phase in a
        two-phase run). The arrays are the gridder's own, made once and cleared only in the tiles
        the previous call filled (a call costs the flow's cells, not the raster's): the next call
        overwrites them, so copy what must outlive it."""
        if self._out is None:
            shape = self.ter.z.shape
            self._out = {k: np.zeros(shape) for k in ("depth", "speed", "basal_excess_pore_pressure", "p_rel",
                                                      "pore_depth")}
        out = self._out
        grids = (out["depth"], out["speed"], out["basal_excess_pore_pressure"], out["p_rel"], out["pore_depth"])
        clear_tiles(self._out_tiles, self._out_tiles.shape[0], self.TILE, *grids)
        fill_fields(self._tiles, self.n_tiles, self.TILE, self.Wa, self.Sv, self._wp(), self.Sp, self.Sr, self.scale,
                    self.cos_grid, self.DRY, *grids)
        self._out_tiles = self._tiles[:self.n_tiles].copy()
        return dict(out)

    def peaks(self, threshold, max_depth, max_speed, max_pb, max_p_rel) -> int:
        """Fold the last ``accumulate`` into the running maxima; returns the cells whose peak
        depth crossed ``threshold`` (see ``update_peaks``)."""
        return update_peaks(self._tiles, self.n_tiles, self.TILE, self.Wa, self.Sv, self._wp(), self.Sp, self.Sr, self.scale,
                     self.cos_grid, self.DRY, threshold, max_depth, max_speed, max_pb, max_p_rel,
                     self._pressures)

    def _wp(self) -> np.ndarray:
        """The pore nodes' weight sum of the last ``accumulate`` (Wa itself when they are all the nodes
        and carry no pressure, see ``scatter``)."""
        return self.Wp if self._pressures else self.Wa
