"""Bed entrainment with a terrain that changes under the flow (thesis 2.4, eq. 4.50).

Each step, every active node erodes at the rate ``e_R`` of the chosen law (m/s, normal to
the bed) where ``[zones] erodible_depth`` leaves bed to take. The volume taken,
``dV = e_R dt A / cos(theta)`` (A the node's plan area, the bed lowered vertically by
``e_R dt / cos``), is capped per DTM cell by what is left of the erodible layer (never deeper
than it, never outside it). The DTM is lowered by what is taken (the flow sees the new
terrain), the node's volume grows by ``dV`` and the entrained material joins at rest (the
node's momentum is unchanged, so its velocity drops by ``vol / (vol + dV)``: the momentum sink
of eq. 4.66). Flow volume minus eroded bed volume is conserved.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from engine.erosion_laws import erosion_rate


@njit(cache=True, nogil=True)
def _demand(x, v, hn, speed, grad, cos, area, active, solid, law_id, params, dt,
            x0, y0, dx, dy, ny, nx, cell_of, dv, demand):
    """Per node the wanted volume dv[i] and per cell the summed demand (m3)."""
    for i in range(x.shape[0]):
        dv[i] = 0.0
        cell_of[i] = -1
        if not active[i] or not solid[i] or hn[i] <= 1e-6 or speed[i] <= 0.0:
            continue
        jx = int(math.floor((x[i, 0] - x0) / dx + 0.5))
        jy = int(math.floor((x[i, 1] - y0) / dy + 0.5)) if ny > 1 else 0
        if jx < 0 or jx >= nx or jy < 0 or jy >= ny:
            continue
        # the bed's slope along the flow, tan = -grad Z . v / |v| (positive downhill, negative
        # where the flow runs up an adverse slope, where the slope laws give no erosion)
        vp = math.sqrt(v[i, 0] ** 2 + v[i, 1] ** 2)
        tan_theta = -(grad[i, 0] * v[i, 0] + grad[i, 1] * v[i, 1]) / vp if vp > 0.0 else 0.0
        e = erosion_rate(law_id, hn[i], speed[i], tan_theta, params)
        if e <= 0.0:
            continue
        c = jy * nx + jx
        cell_of[i] = c
        dv[i] = e * dt * area[i] / cos[i]
        demand[c] += dv[i]


@njit(cache=True, nogil=True)
def _apply(dv, cell_of, demand, cells, avail_vol, taken):
    """Cap each node's dv where its cell's demand exceeds what the cell has left
    (``avail_vol[k]`` for the flat cell ``cells[k]``, sorted); ``taken`` per flat cell."""
    for i in range(dv.shape[0]):
        c = cell_of[i]
        if c < 0:
            continue
        left = avail_vol[np.searchsorted(cells, c)]
        if demand[c] > left:
            f = left / demand[c] if demand[c] > 0 else 0.0
            dv[i] *= f
        taken[c] += dv[i]


class Entrainment:
    """Callable erosion step of the time loop (one-phase and two-phase solid nodes).

    It owns its copy of the terrain (``terrain``): the bed it lowers is the one the flow runs
    on (the solver is given ``entrainment.terrain``), while the scene's DTM stays the
    original for the outputs."""

    def __init__(self, terrain, erodible: np.ndarray, law_id: int, params: np.ndarray, por_bed: float = 0.0):
        terrain = dataclasses.replace(terrain, z=terrain.z.copy(), walls=list(terrain.walls),
                                      derivs=None)
        self.ter = terrain
        self.law_id = law_id
        self.params = params
        self.cos = 1.0 / np.sqrt(1.0 + terrain.derivs[1] ** 2 + terrain.derivs[2] ** 2)
        # erodible depth is given normal to the bed; the layer's vertical thickness:
        self.avail = np.maximum(erodible, 0.0) / self.cos  # (ny, nx), vertical m
        self.eroded = np.zeros_like(self.avail)  # vertical m taken so far
        self.cell_area = terrain.dx * (terrain.dy if terrain.z.shape[0] > 1 else 1.0)
        if terrain.z.shape[0] == 1:
            self.cell_area = terrain.dx  # 1D: volume per unit width
        self.volume_eroded = 0.0
        self.volume_added_phase = [0.0, 0.0]  # what joined the solid (or mixture) and fluid nodes
        self.por_bed = por_bed  # two-phase: the pore water of the bed joins the fluid nodes
        self._demand = np.zeros(0)  # per flat DTM cell, kept between steps (zeroed where used)
        self._taken = np.zeros(0)

    @property
    def terrain(self):
        return self.ter

    def __call__(self, P, rhs0, dt):
        ter = self.ter
        ny, nx = ter.z.shape
        area = np.where(P.H > 0, P.vol / np.maximum(P.H, 1e-300), 0.0)
        solid = np.ones(P.n, np.bool_) if P.phase is None else (P.phase == 0)
        dv = np.zeros(P.n)
        cell = np.full(P.n, -1, np.int64)
        if self._demand.shape[0] != ny * nx:
            self._demand = np.zeros(ny * nx)
            self._taken = np.zeros(ny * nx)
        demand, taken = self._demand, self._taken  # zero outside the cells of a step
        _demand(P.x, P.v, rhs0.hn, rhs0.speed, rhs0.grad, rhs0.cos, area, P.active, solid, self.law_id, self.params, dt,
                ter.x0, ter.y0, ter.dx, ter.dy, ny, nx, cell, dv, demand)
        cells = np.unique(cell[cell >= 0])  # the DTM cells (flat) some node erodes this step
        if not dv.any():
            demand[cells] = 0.0
            return
        avail, eroded, z = self.avail.ravel(), self.eroded.ravel(), ter.z.ravel()  # views
        left = np.maximum(avail[cells] - eroded[cells], 0.0)
        _apply(dv, cell, demand, cells, left * self.cell_area, taken)
        dz = np.minimum(taken[cells] / self.cell_area, left)
        eroded[cells] += dz
        z[cells] -= dz
        demand[cells] = 0.0
        taken[cells] = 0.0
        rows, cols = np.divmod(cells, nx)
        ter.update_derivatives((int(rows.min()), int(rows.max())), (int(cols.min()), int(cols.max())))
        dvol = dv
        if P.phase is not None and self.por_bed > 0:
            dvol = _split_two_phase(P, ter, dv, cell, cells, self.por_bed)
        vol_new = P.vol + dvol
        if P.phase is None:
            self.volume_added_phase[0] += float(dvol.sum())
        else:
            for ph in (0, 1):
                self.volume_added_phase[ph] += float(dvol[P.phase == ph].sum())
        P.v = P.v * (P.vol / vol_new)[:, None]  # entrained material joins at rest
        P.vol = vol_new
        P.H = P.H + dvol / np.maximum(area, 1e-300)
        self.volume_eroded += float(dv.sum())

    def erosion_depth(self) -> np.ndarray:
        """Eroded bed depth normal to the (original) bed, m."""
        return self.eroded * self.cos


def _split_two_phase(P, ter, dv, cell, cells, por_bed):
    """Two phases: the solid node keeps the grains (1 - por_bed) dv; the pore water por_bed dv of
    each DTM cell goes to the fluid nodes in that cell, in proportion to their volumes, or to
    the nearest fluid node where the cell holds none. Returns the volume added per node.
    The sums run over the cells eroded this step only (``cells``: their sorted flat indices,
    those of ``cell >= 0``)."""
    dvol = np.zeros(P.n)
    solid = P.phase == 0
    src = solid & (cell >= 0)
    at = np.searchsorted(cells, cell[src])  # each eroding node's cell in ``cells``
    water = np.bincount(at, weights=por_bed * dv[src], minlength=cells.shape[0])
    dvol[solid] = (1.0 - por_bed) * dv[solid]
    fluid = (P.phase == 1) & P.active
    if fluid.any():
        fidx = np.nonzero(fluid)[0]
        fcell = _cells_of(ter, P.x[fidx])
        pos = np.minimum(np.searchsorted(cells, fcell), cells.shape[0] - 1)
        inside = cells[pos] == fcell  # the fluid nodes standing in an eroded cell
        vol_f = P.vol[fidx[inside]]
        tot = np.bincount(pos[inside], weights=vol_f, minlength=cells.shape[0])
        t = tot[pos[inside]]
        share = np.where(t > 0, vol_f / np.maximum(t, 1e-300), 0.0)
        dvol[fidx[inside]] += water[pos[inside]] * share
        left = np.where(tot > 0, 0.0, water)
    else:
        left = water
    # water of cells holding no fluid node goes to the fluid node nearest to the eroding solid
    # node (to the solid node itself, as bulk, when the run has no active fluid node at all)
    if left.any():
        has = dv[src] > 0
        idx = np.nonzero(src)[0][has]
        c = at[has]
        dem = np.bincount(c, weights=dv[idx], minlength=cells.shape[0])
        w = np.where(dem[c] > 0, left[c] * dv[idx] / np.maximum(dem[c], 1e-300), 0.0)
        sel = w > 0
        if fluid.any():
            from scipy.spatial import cKDTree

            _, k = cKDTree(P.x[fidx]).query(P.x[idx[sel]])
            np.add.at(dvol, fidx[k], w[sel])
        else:
            dvol[idx[sel]] += w[sel]
    return dvol


def _cells_of(ter, x):
    ny, nx = ter.z.shape
    jx = np.clip(np.floor((x[:, 0] - ter.x0) / ter.dx + 0.5).astype(np.int64), 0, nx - 1)
    jy = np.clip(np.floor((x[:, 1] - ter.y0) / ter.dy + 0.5).astype(np.int64), 0, ny - 1) if ny > 1 \
        else np.zeros(x.shape[0], np.int64)
    return jy * nx + jx
