"""Cell linked-list neighbour search (thesis 4.8.5).

Cells of size >= the largest support radius; a counting sort gives, for every cell, the
contiguous slice of particle indices in it. Gather loops visit the 3 x 3 block of cells
around a particle (1D runs use a single row of cells). ``all_pairs`` is the O(N^2)
oracle used by the tests only.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


class CellList:
    """Arrays of one cell list; passed to kernels unpacked (see ``unpack``)."""

    __slots__ = ("start", "index", "xmin", "ymin", "size", "ncx", "ncy", "reach")

    def __init__(self, start, index, xmin, ymin, size, ncx, ncy, reach=1):
        self.start, self.index = start, index
        self.xmin, self.ymin, self.size, self.ncx, self.ncy = xmin, ymin, size, ncx, ncy
        self.reach = reach

    def unpack(self):
        return self.start, self.index, self.xmin, self.ymin, self.size, self.ncx, self.ncy, self.reach


@njit(cache=True)
def _bin(x, active, xmin, ymin, size, ncx, ncy):
    n = x.shape[0]
    cell = np.empty(n, np.int64)
    counts = np.zeros(ncx * ncy + 1, np.int64)
    for i in range(n):
        if not active[i]:
            cell[i] = -1
            continue
        ix = int((x[i, 0] - xmin) / size)
        iy = int((x[i, 1] - ymin) / size)
        ix = min(max(ix, 0), ncx - 1)
        iy = min(max(iy, 0), ncy - 1)
        c = iy * ncx + ix
        cell[i] = c
        counts[c + 1] += 1
    for c in range(ncx * ncy):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    index = np.empty(counts[-1], np.int64)
    for i in range(n):
        c = cell[i]
        if c >= 0:
            index[fill[c]] = i
            fill[c] += 1
    return counts, index


def build(x: np.ndarray, radius: float, active: np.ndarray | None = None, reach: int = 1) -> CellList:
    """Cell list of positions ``x`` (N, 2) for interaction radii up to ``radius``: cells of
    size ``radius / reach``, visited ``reach`` cells either side. reach = 2 (5 x 5 cells) scans
    ~30 % fewer candidates but measured no faster here (benchmarks/bench_rhs.py), so 1 is the
    default."""
    size = radius / reach
    if active is None:
        active = np.ones(x.shape[0], np.bool_)
    if x.shape[0] == 0 or not active.any():
        return CellList(np.zeros(2, np.int64), np.zeros(0, np.int64), 0.0, 0.0, size, 1, 1, reach)
    xa = x[active]
    xmin, ymin = xa[:, 0].min() - 1e-9, xa[:, 1].min() - 1e-9
    ncx = max(1, int(math.floor((xa[:, 0].max() - xmin) / size)) + 1)
    ncy = max(1, int(math.floor((xa[:, 1].max() - ymin) / size)) + 1)
    # Guard against pathological spreads (a handful of particles far apart).
    while ncx * ncy > 4 * reach * reach * x.shape[0] + 1024:
        size *= 1.5
        ncx = max(1, int(math.floor((xa[:, 0].max() - xmin) / size)) + 1)
        ncy = max(1, int(math.floor((xa[:, 1].max() - ymin) / size)) + 1)
    start, index = _bin(x, active, xmin, ymin, size, ncx, ncy)
    return CellList(start, index, xmin, ymin, size, ncx, ncy, reach)


@njit(cache=True, inline="always")
def cell_of(px, py, xmin, ymin, size, ncx, ncy):
    ix = int(math.floor((px - xmin) / size))
    iy = int(math.floor((py - ymin) / size))
    return ix, iy


@njit(cache=True, inline="always")
def _count_one(i, x, radius, start, index, xmin, ymin, size, ncx, ncy, reach):
    """Neighbours j != i of particle i within radius[i]."""
    ix, iy = cell_of(x[i, 0], x[i, 1], xmin, ymin, size, ncx, ncy)
    c = 0
    r2 = radius[i] * radius[i]
    for cy in range(max(iy - reach, 0), min(iy + reach + 1, ncy)):
        for cx in range(max(ix - reach, 0), min(ix + reach + 1, ncx)):
            cc = cy * ncx + cx
            for k in range(start[cc], start[cc + 1]):
                j = index[k]
                if j == i:
                    continue
                dx = x[i, 0] - x[j, 0]
                dy = x[i, 1] - x[j, 1]
                if dx * dx + dy * dy < r2:
                    c += 1
    return c


@njit(parallel=True, cache=True)
def count_pairs(x, nq, radius, start, index, xmin, ymin, size, ncx, ncy, reach, out):
    """Number of neighbours j != i within ``radius[i]`` of each query particle i < nq."""
    for i in prange(nq):
        out[i] = _count_one(i, x, radius, start, index, xmin, ymin, size, ncx, ncy, reach)


@njit(cache=True)
def list_pairs(x, nq, radius, start, index, xmin, ymin, size, ncx, ncy, reach):
    """All (i, j), i < nq, j != i, |x_i - x_j| < radius[i], as an (M, 2) array."""
    # counted serially here: a cached serial function calling the cached parallel count_pairs
    # can crash numba 0.68 when the caches were written by different processes
    counts = np.zeros(nq, np.int64)
    for i in range(nq):
        counts[i] = _count_one(i, x, radius, start, index, xmin, ymin, size, ncx, ncy, reach)
    out = np.empty((counts.sum(), 2), np.int64)
    p = 0
    for i in range(nq):
        ix, iy = cell_of(x[i, 0], x[i, 1], xmin, ymin, size, ncx, ncy)
        r2 = radius[i] * radius[i]
        for cy in range(max(iy - reach, 0), min(iy + reach + 1, ncy)):
            for cx in range(max(ix - reach, 0), min(ix + reach + 1, ncx)):
                cc = cy * ncx + cx
                for k in range(start[cc], start[cc + 1]):
                    j = index[k]
                    if j == i:
                        continue
                    dx = x[i, 0] - x[j, 0]
                    dy = x[i, 1] - x[j, 1]
                    if dx * dx + dy * dy < r2:
                        out[p, 0] = i
                        out[p, 1] = j
                        p += 1
    return out


@njit(cache=True)
def all_pairs(x, nq, radius, active):
    """O(N^2) oracle of ``list_pairs``."""
    n = x.shape[0]
    res = []
    for i in range(nq):
        if not active[i]:
            continue
        r2 = radius[i] * radius[i]
        for j in range(n):
            if j == i or not active[j]:
                continue
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            if dx * dx + dy * dy < r2:
                res.append((i, j))
    out = np.empty((len(res), 2), np.int64)
    for k in range(len(res)):
        out[k, 0] = res[k][0]
        out[k, 1] = res[k][1]
    return out
