"""The gridding's scatter and gridding lengths against plain references.

``gridding.scatter`` visits each support row's chord of the disc only and evaluates the kernel
without branches; the reference is the plain double loop over the support box with
``kernels.W`` (eq. 4.14): every sum must agree to 1e-12 of its largest value (rounding only),
for the three kernels, in 1D and 2D, with and without the pore sums, and on the same tiles.
``gridding.grid_lengths`` (a ring search in a cell list that stops at the scanned square's
nearest side) must give, bit for bit, max(h_sm, k_h d_k, dx) with d_k the k-th nearest active
node by brute force, capped at ``ISOLATED max(h_sm, dx)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine import gridding, neighbours, sph
from engine.kernels import SUPPORT, W


def _reference(x, vol, b, speed, pb, p_rel, active, pore, kernel_id, dim, x0, y0, dx, dy, shape):
    """Plain double loop over every node's support box."""
    sums = [np.zeros(shape) for _ in range(5)]
    ny, nx = shape
    for j in range(x.shape[0]):
        if not active[j] or vol[j] <= 0:
            continue
        r = SUPPORT[kernel_id] * b[j]
        for cy in range(ny if dim == 2 else 1):
            for cx in range(nx):
                rx = x0 + cx * dx - x[j, 0]
                ry = 0.0 if dim == 1 else y0 + cy * dy - x[j, 1]
                rr = math.hypot(rx, ry)
                if rr >= r:
                    continue
                w = vol[j] * W(kernel_id, rr, b[j], dim)
                sums[0][cy, cx] += w
                sums[1][cy, cx] += w * speed[j]
                if pore[j]:
                    sums[2][cy, cx] += w
                    sums[3][cy, cx] += w * pb[j]
                    sums[4][cy, cx] += w * p_rel[j]
    return sums


@pytest.mark.parametrize("kernel_id", [0, 1, 2])
@pytest.mark.parametrize("dim", [1, 2])
def test_scatter_equals_the_plain_double_loop(kernel_id, dim):
    rng = np.random.default_rng(7 + kernel_id + 10 * dim)
    n, nx, ny = 40, 37, (29 if dim == 2 else 1)
    x0, y0, dx, dy = 100.0, -50.0, 2.0, 2.0
    x = np.zeros((n, 2))
    x[:, 0] = rng.uniform(x0 - 5, x0 + nx * dx + 5, n)  # some supports cut by the raster's edge
    if dim == 2:
        x[:, 1] = rng.uniform(y0 - 5, y0 + ny * dy + 5, n)
    vol = rng.uniform(0.5, 3.0, n)
    vol[3] = 0.0
    b = rng.uniform(1.0, 9.0, n)  # up to 27 cells wide (quintic, 3 b)
    speed, pb, p_rel = rng.uniform(0, 20, n), rng.uniform(0, 5e3, n), rng.uniform(0, 1, n)
    active = rng.random(n) > 0.1
    pore = rng.random(n) > 0.3
    ref = _reference(x, vol, b, speed, pb, p_rel, active, pore, kernel_id, dim, x0, y0, dx, dy, (ny, nx))
    tile = 8
    mark = np.zeros(((ny + tile - 1) // tile, (nx + tile - 1) // tile), np.bool_)
    tiles = np.zeros(mark.size, np.int64)
    got = [np.full((ny, nx), 7.0) for _ in range(5)]  # garbage in the previous call's tiles
    mark[:] = True
    tiles[:] = np.arange(mark.size)
    nt = gridding.scatter(x, vol, b, speed, pb, p_rel, active, pore, kernel_id, dim, x0, y0, dx, dy, tile, mark,
                          tiles, mark.size, *got, True)
    for g, r in zip(got, ref, strict=True):
        assert np.abs(g - r).max() <= 1e-12 * np.abs(r).max()
    # outside the listed tiles every sum is zero, and every cell with weight is in a listed tile
    listed = np.zeros(mark.shape, np.bool_)
    ty, tx = np.divmod(tiles[:nt], mark.shape[1])
    listed[ty, tx] = True
    cover = np.kron(listed, np.ones((tile, tile), np.bool_))[:ny, :nx]
    assert not (ref[0] > 0)[~cover].any()
    assert listed.sum() == nt


@pytest.mark.parametrize("dim", [1, 2])
@pytest.mark.parametrize("via", ["ring", "pairs"])
def test_grid_lengths_equal_the_brute_force_kth_nearest(dim, via):
    """``via = "pairs"``: the pairs the physics' depth pass keeps (``sph.depth`` over a neighbour
    list built at positions the nodes have since moved from, within its skin) serve the nodes they
    can (``lengths_from_pairs``) and the ring search the rest (the strays): the same lengths, bit
    for bit."""
    rng = np.random.default_rng(3 + dim)
    n = 300
    x = np.zeros((n, 2))
    x[:, 0] = np.concatenate([rng.uniform(0, 60, n - 20), rng.uniform(-400, 400, 20)])  # a sheet and strays
    if dim == 2:
        x[:, 1] = np.concatenate([rng.uniform(0, 40, n - 20), rng.uniform(-300, 300, 20)])
    hsm = rng.uniform(1.5, 4.0, n)
    active = rng.random(n) > 0.05
    group = (rng.random(n) > 0.5).astype(np.int8)  # two phases: the spacing is counted within a node's own
    k, factor, floor = gridding.NEAREST[dim], 1.3, 2.0
    out = np.empty(n)
    todo = np.ones(n, np.bool_)
    if via == "pairs":
        nl = neighbours.VerletList(SUPPORT[0], 0.2, np.zeros((0, 4)))
        nl.rebuild(x, np.zeros_like(x), hsm, active)
        x = x + rng.uniform(-0.1, 0.1, x.shape) * (dim == 2 or np.array([1.0, 0.0]))
        assert nl.valid(x, hsm, active)
        m = nl.n_pairs
        cnt, pj, pdx, pdy, pdw = np.zeros(n, np.int64), np.zeros(m, np.int32), np.zeros(m), np.zeros(m), np.zeros(m)
        sph.depth(x, np.ones(n), np.ones(n), hsm, active, n, 0, dim, False, 1.0, nl.off, nl.nbr, np.zeros(n),
                  np.zeros(n), cnt, pj, pdx, pdy, pdw)
        left = gridding.lengths_from_pairs(hsm, active, group, k, factor, floor, nl.off, cnt, pj, pdx, pdy, nl.sup,
                                           out, todo)
        assert 0 < left < active.sum() and left == todo.sum()  # both paths serve nodes
    cl = neighbours.build(x, max(float(hsm[active].max()), floor), active)
    gridding.grid_lengths(x, hsm, active, group, k, factor, floor, cl.start, cl.index, cl.xmin, cl.ymin, cl.size, cl.ncx,
                          cl.ncy, out, todo)
    ia = np.flatnonzero(active)
    for i in range(n):
        if not active[i]:
            assert out[i] == hsm[i]
            continue
        same = ia[(ia != i) & (group[ia] == group[i])]
        ddx, ddy = x[i, 0] - x[same, 0], x[i, 1] - x[same, 1]
        d2 = np.sort(ddx * ddx + ddy * ddy)
        rmax = gridding.ISOLATED * max(hsm[i], floor)
        d = min(math.sqrt(d2[k - 1]), rmax)
        assert out[i] == max(hsm[i], factor * d, floor)
    assert (out[active] > hsm[active]).any()  # the spacing term is exercised


def test_peaks_count_the_footprint_as_it_grows():
    """``Gridder.peaks`` returns the cells whose peak depth crossed the threshold in that call, so
    the sum over the calls is the footprint (cells with max_depth > threshold) without a pass over
    the raster: equal, cell for cell in count, to ``count_nonzero`` after every call of a flow that
    moves, spreads and thins over a raster (some cells crossed at once, some grown into later)."""
    from engine.gridding import Gridder
    from engine.terrain import Terrain

    rng = np.random.default_rng(3)
    cell, thr = 2.0, 0.05
    ter = Terrain(np.zeros((60, 90)), 0.0, 0.0, cell, cell, crs="EPSG:32633")
    g = Gridder(ter, 2, 0, 1.0, 1.3)
    peaks = [np.zeros(ter.z.shape), np.zeros(ter.z.shape), np.full(ter.z.shape, -np.inf),
             np.full(ter.z.shape, -np.inf)]
    n = 120
    x0 = np.stack([rng.uniform(20, 40, n), rng.uniform(40, 80, n)], axis=1)
    speed, zeros, active = rng.uniform(0, 5, n), np.zeros(n), np.ones(n, np.bool_)
    count, grew = 0, 0
    for k in range(40):
        x = x0 + np.array([2.5 * k, 0.0]) + rng.normal(0, 0.3, x0.shape) * k / 10
        vol = np.full(n, cell * cell * 0.3 / (1 + 0.1 * k))  # thins: late cells stay under thr
        hsm = np.full(n, 1.3 * cell * (1 + 0.02 * k))
        d = g.peaks(thr, *peaks) if g.accumulate(x, vol, hsm, speed, zeros, zeros, active, active) else 0
        count += d
        grew += d > 0
        assert count == np.count_nonzero(peaks[0] > thr), k
    assert grew > 10 and 0 < count < peaks[0].size  # the footprint grew over many calls
    assert np.count_nonzero((peaks[0] > 0) & (peaks[0] <= thr)) > 0  # and thin cells stayed out
