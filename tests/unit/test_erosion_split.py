"""The two-phase split of the entrained bed (engine.erosion._split_two_phase) against a
plain per-cell computation of what the model says:

* a solid node keeps the grains ``(1 - n) dv`` of what it eroded;
* the pore water ``n sum dv`` of a DTM cell goes to the active fluid nodes standing in that
  cell, in proportion to their volumes;
* the water of a cell holding no fluid node goes, per eroding solid node (its share dv of the
  cell's demand), to the fluid node nearest to that solid node.

Tolerance: 1e-12 relative (the same sums in another order)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from engine.erosion import _cells_of, _split_two_phase
from engine.terrain import Terrain


def _reference(P, ter, dv, cell, n):
    out = np.zeros(P.n)
    fluid = [i for i in range(P.n) if P.phase[i] == 1 and P.active[i]]
    fcell = dict(zip(fluid, _cells_of(ter, P.x[fluid]))) if fluid else {}
    for i in range(P.n):
        if P.phase[i] == 0:
            out[i] += (1.0 - n) * dv[i]
    for c in sorted(set(cell[(P.phase == 0) & (cell >= 0)])):
        src = [i for i in range(P.n) if P.phase[i] == 0 and cell[i] == c]
        water = n * sum(dv[i] for i in src)
        here = [j for j in fluid if fcell[j] == c]
        if here:
            tot = sum(P.vol[j] for j in here)
            for j in here:
                out[j] += water * P.vol[j] / tot
            continue
        dem = sum(dv[i] for i in src if dv[i] > 0)
        for i in src:
            if dv[i] <= 0 or dem <= 0:
                continue
            w = water * dv[i] / dem
            if fluid:
                j = min(fluid, key=lambda f: float(np.hypot(*(P.x[f] - P.x[i]))))
                out[j] += w
            else:
                out[i] += w
    return out


def test_split_matches_the_per_cell_rule():
    rng = np.random.default_rng(3)
    ter = Terrain(z=np.zeros((12, 15)), x0=0.0, y0=0.0, dx=2.0, dy=2.0)
    checked = 0
    for trial in range(20):
        n_nodes = 60
        phase = rng.integers(0, 2, n_nodes).astype(np.int8)
        if trial == 0:
            phase[:] = 0  # no fluid node at all: the water stays with the solid, as bulk
        P = SimpleNamespace(n=n_nodes, phase=phase, active=rng.random(n_nodes) > 0.1,
                            vol=rng.uniform(0.5, 3.0, n_nodes), x=rng.uniform(0.0, 28.0, (n_nodes, 2)))
        cell = np.where((phase == 0) & (rng.random(n_nodes) > 0.3), _cells_of(ter, P.x), -1)
        dv = np.where(cell >= 0, rng.uniform(0.0, 0.2, n_nodes), 0.0)
        dv[rng.random(n_nodes) < 0.1] = 0.0
        got = _split_two_phase(P, ter, dv, cell, np.unique(cell[cell >= 0]), 0.35)
        want = _reference(P, ter, dv, cell, 0.35)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-15), trial
        assert abs(got.sum() - dv.sum()) <= 1e-12 * max(dv.sum(), 1.0)
        checked += 1
    assert checked == 20
