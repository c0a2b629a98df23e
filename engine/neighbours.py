"""Neighbour search (thesis 4.8.5): cell lists and Verlet neighbour lists kept over steps.

``VerletList`` holds, for every real node i, the nodes j (real nodes and wall ghosts) with
``|x_i - x_j| < sup (h_i + h_j) / 2 + skin`` at the time of its build, in CSR form
(``off[i] : off[i + 1]`` of ``nbr``), built in one pass into a padded buffer and packed. The gather passes of one evaluation (``engine/rhs.py``)
walk it and keep the pairs inside the kernel's support. It stays valid while no pair can have
come closer than the skin allows: with ``d_i = |dx_i - u| + sup max(h_i - h_i,build, 0) / 2``
(``dx_i`` the displacement since the build, ``u`` the mean displacement where there are no
walls, else 0) a pair's distance shrinks by at most ``d_i + d_j``, so the list is rebuilt as
soon as ``2 max_i d_i > skin`` (checked before every evaluation, never skipped).

Cells are sized from the support of the mean smoothing length plus the skin (not the largest
h), and a node whose support reaches farther visits as many cells as it needs
(``reach_i``); the one cell walk of the engine is ``_scan``. ``build`` (a plain cell list)
and ``all_pairs`` (the O(N^2) oracle) serve the gridding and the tests.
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


@njit(cache=True, nogil=True)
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
    size ``radius / reach``, visited ``reach`` cells either side."""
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
def _scan(i, x, hsm, sup, skin, hsm_max, start, index, xmin, ymin, size, ncx, ncy, out, pos, cap):
    """The cell walk: the nodes j != i within ``sup (h_i + h_j)/2 + skin`` of node i, the
    first ``cap`` of them written to out[pos:]; returns their number."""
    x_i = x[i, 0]
    y_i = x[i, 1]
    hsm_i = hsm[i]
    reach = int(math.ceil((sup * 0.5 * (hsm_i + hsm_max) + skin) / size))
    ix = int(math.floor((x_i - xmin) / size))
    iy = int(math.floor((y_i - ymin) / size))
    c = 0
    for cy in range(max(iy - reach, 0), min(iy + reach + 1, ncy)):
        for cx in range(max(ix - reach, 0), min(ix + reach + 1, ncx)):
            cc = cy * ncx + cx
            for k in range(start[cc], start[cc + 1]):
                j = index[k]
                if j == i:
                    continue
                dx = x_i - x[j, 0]
                dy = y_i - x[j, 1]
                rs = sup * 0.5 * (hsm_i + hsm[j]) + skin
                if dx * dx + dy * dy < rs * rs:
                    if c < cap:
                        out[pos + c] = j
                    c += 1
    return c


@njit(parallel=True, nogil=True, cache=True)
def _verlet_fill(x, hsm, nreal, active, sup, skin, hsm_max, start, index, xmin, ymin, size, ncx, ncy,
                 cap, buf, counts):
    """One pass: node i's list into buf[i cap : i cap + cap] and its length into counts[i]
    (a length over cap means the caller must enlarge cap and call again; cap = 0 counts)."""
    for i in prange(nreal):
        if not active[i]:
            counts[i] = 0
            continue
        counts[i] = _scan(i, x, hsm, sup, skin, hsm_max, start, index, xmin, ymin, size, ncx, ncy,
                          buf, i * cap, cap)


@njit(cache=True, nogil=True)
def _compact(buf, counts, cap, n, off):
    """The padded lists of ``_verlet_fill`` packed in place into CSR form (off[i] <= i cap)."""
    off[0] = 0
    for i in range(n):
        off[i + 1] = off[i] + counts[i]
    for i in range(n):
        b = i * cap
        o = off[i]
        if o != b:
            for c in range(counts[i]):
                buf[o + c] = buf[b + c]


@njit(cache=True, nogil=True)
def _drift(x, x_ref, hsm, hsm_ref, active, n, sup, use_mean):
    """Largest d_i = |dx_i - u| + sup max(h_i - h_ref_i, 0) / 2 over the active nodes."""
    ux = 0.0
    uy = 0.0
    if use_mean:
        m = 0
        for i in range(n):
            if active[i]:
                ux += x[i, 0] - x_ref[i, 0]
                uy += x[i, 1] - x_ref[i, 1]
                m += 1
        if m > 0:
            ux /= m
            uy /= m
    d = 0.0
    for i in range(n):
        if not active[i]:
            continue
        ex = x[i, 0] - x_ref[i, 0] - ux
        ey = x[i, 1] - x_ref[i, 1] - uy
        di = math.sqrt(ex * ex + ey * ey)
        dhsm = hsm[i] - hsm_ref[i]
        if dhsm > 0.0:
            di += 0.5 * sup * dhsm
        if di > d:
            d = di
    return d


@njit(cache=True, inline="always")
def wall_frame(walls, w):
    """Wall segment w as (a_x, a_y, t_x, t_y, L): its start, unit tangent and length; the
    unit normal is (-t_y, t_x). A segment of length 0 gives L = 0 (and t = 0)."""
    ax_, ay_ = walls[w, 0], walls[w, 1]
    tx = walls[w, 2] - ax_
    ty = walls[w, 3] - ay_
    L = math.sqrt(tx * tx + ty * ty)
    if L > 0.0:
        tx /= L
        ty /= L
    return ax_, ay_, tx, ty, L


@njit(cache=True, nogil=True)
def ghost_sources(x, hsm, active, nreal, walls, sup, skin):
    """Wall ghosts of the real nodes within ``sup h_i + skin`` of a wall segment: returns
    (src, wall) — the node mirrored and the wall index of every ghost."""
    nw = walls.shape[0]
    cap = 16
    src = np.empty(cap, np.int64)
    wid = np.empty(cap, np.int64)
    n = 0
    for w in range(nw):
        ax_, ay_, tx, ty, L = wall_frame(walls, w)
        if L == 0.0:
            continue
        for i in range(nreal):
            if not active[i]:
                continue
            rx = x[i, 0] - ax_
            ry = x[i, 1] - ay_
            d = -rx * ty + ry * tx
            s = rx * tx + ry * ty
            rad = sup * hsm[i] + skin
            if abs(d) >= rad or s < -rad or s > L + rad:
                continue
            if n == cap:
                cap *= 2
                src2 = np.empty(cap, np.int64)
                wid2 = np.empty(cap, np.int64)
                src2[:n] = src[:n]
                wid2[:n] = wid[:n]
                src, wid = src2, wid2
            src[n] = i
            wid[n] = w
            n += 1
    return src[:n], wid[:n]


@njit(cache=True, nogil=True, fastmath=True)
def mirror_ghosts(x, v, hsm, nreal, src, wid, walls, sup, x_ext, v_ext, active_ext):
    """Ghost g = nreal + k: the mirror image of node src[k] across wall wid[k], its normal
    velocity reversed (free slip); active while the node lies within ``sup h`` of the wall."""
    for k in range(src.shape[0]):
        i = src[k]
        ax_, ay_, tx, ty, L = wall_frame(walls, wid[k])
        nx_ = -ty
        ny_ = tx
        rx = x[i, 0] - ax_
        ry = x[i, 1] - ay_
        d = rx * nx_ + ry * ny_
        s = rx * tx + ry * ty
        rad = sup * hsm[i]
        g = nreal + k
        x_ext[g, 0] = x[i, 0] - 2.0 * d * nx_
        x_ext[g, 1] = x[i, 1] - 2.0 * d * ny_
        vn = v[i, 0] * nx_ + v[i, 1] * ny_
        v_ext[g, 0] = v[i, 0] - 2.0 * vn * nx_
        v_ext[g, 1] = v[i, 1] - 2.0 * vn * ny_
        active_ext[g] = not (abs(d) >= rad or s < -rad or s > L + rad)


class VerletList:
    """Neighbour lists of the real nodes over the real nodes and their wall ghosts, kept
    while valid (see the module docstring); ``n_builds`` counts the rebuilds."""

    def __init__(self, support: float, skin_factor: float, walls: np.ndarray):
        self.sup = support
        self.skin_factor = skin_factor
        self.walls = walls
        self.n = -1
        self.skin = 0.0
        self.x_ref = np.zeros((0, 2))
        self.hsm_ref = np.zeros(0)
        self.off = np.zeros(1, np.int64)
        self.nbr = np.zeros(0, np.int32)
        self.src = np.zeros(0, np.int64)
        self.wid = np.zeros(0, np.int64)
        self.n_builds = 0
        self.cap = 0  # room per node in the one-pass build (grown when a list outgrows it)
        self._counts = np.zeros(0, np.int64)
        self.x_ext = np.zeros((0, 2))  # positions of real nodes and ghosts at the build
        self.active_ext = np.zeros(0, np.bool_)

    @property
    def ng(self) -> int:
        return int(self.src.shape[0])

    def valid(self, x: np.ndarray, hsm: np.ndarray, active: np.ndarray) -> bool:
        if x.shape[0] != self.n:
            return False
        d = _drift(x, self.x_ref, hsm, self.hsm_ref, active, self.n, self.sup, self.walls.shape[0] == 0)
        return 2.0 * d <= self.skin

    def ensure(self, x, v, hsm, active) -> bool:
        """Rebuild if the list may miss a pair; returns True when it was rebuilt."""
        if self.valid(x, hsm, active):
            return False
        self.rebuild(x, v, hsm, active)
        return True

    def rebuild(self, x, v, hsm, active):
        n = x.shape[0]
        self.n = n
        hsm_act = hsm[active] if active.any() else hsm
        hsm_typ = float(hsm_act.mean()) if hsm_act.size else 1.0
        hsm_max = float(hsm_act.max()) if hsm_act.size else 1.0
        self.skin = self.skin_factor * self.sup * hsm_typ
        if self.walls.shape[0]:
            self.src, self.wid = ghost_sources(x, hsm, active, n, self.walls, self.sup, self.skin)
        else:
            self.src = np.zeros(0, np.int64)
            self.wid = np.zeros(0, np.int64)
        ng = self.src.shape[0]
        if self.x_ext.shape[0] != n + ng:
            self.x_ext = np.empty((n + ng, 2))
            self.active_ext = np.empty(n + ng, np.bool_)
            self.hsm_ext = np.empty(n + ng)
        self.x_ext[:n] = x
        self.active_ext[:n] = active
        self.hsm_ext[:n] = hsm
        if ng:
            mirror_ghosts(x, v, hsm, n, self.src, self.wid, self.walls, self.sup, self.x_ext, np.empty((n + ng, 2)),
                          self.active_ext)
            self.active_ext[n:] = True  # every candidate ghost is binned
            self.hsm_ext[n:] = hsm[self.src]
        size = self.sup * hsm_typ + self.skin
        cl = build(self.x_ext, size, self.active_ext)
        if self._counts.shape[0] != n:
            self._counts = np.empty(n, np.int64)
            self.off = np.zeros(n + 1, np.int64)
        counts = self._counts
        args = (self.x_ext, self.hsm_ext, n, self.active_ext, self.sup, self.skin, hsm_max, cl.start, cl.index, cl.xmin,
                cl.ymin, cl.size, cl.ncx, cl.ncy)
        while True:
            if self.nbr.shape[0] < n * self.cap:
                self.nbr = np.empty(n * self.cap, np.int32)
            _verlet_fill(*args, self.cap, self.nbr, counts)
            mx = int(counts.max()) if n else 0
            if mx <= self.cap:
                break
            self.cap = int(1.3 * mx) + 8  # a list outgrew its room (or the first build): again
        _compact(self.nbr, counts, self.cap, n, self.off)
        self.x_ref = x.copy()
        self.hsm_ref = hsm.copy()
        self.n_builds += 1

    @property
    def n_pairs(self) -> int:
        return int(self.off[-1])


@njit(cache=True, nogil=True)
def all_pairs(x, nq, radius, active):
    """O(N^2) oracle: all (i, j), i < nq, j != i, both active, |x_i - x_j| < radius[i]."""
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
