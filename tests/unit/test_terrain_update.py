"""The windowed terrain update (entrainment lowers a few cells a step) against a full update.

Closed form compared with: ``np.gradient`` of the whole grid, the same central and one-sided
differences; the windowed derivatives must equal it exactly (tolerance 0), inside, at the
edges and at the corners, in 2D and in 1D."""

from __future__ import annotations

import numpy as np
import pytest

from engine.terrain import Terrain


@pytest.mark.parametrize("shape", [(23, 31), (1, 40), (5, 6)])
def test_windowed_update_equals_full(shape):
    rng = np.random.default_rng(7)
    z = rng.normal(size=shape) + np.linspace(0.0, 30.0, shape[1])[None, :]
    ter = Terrain(z=z.copy(), x0=0.0, y0=0.0, dx=2.0, dy=3.0)
    ny, nx = shape
    checked = 0
    for _ in range(40):
        r0 = int(rng.integers(0, ny))
        r1 = min(ny - 1, r0 + int(rng.integers(0, 3)))
        c0 = int(rng.integers(0, nx))
        c1 = min(nx - 1, c0 + int(rng.integers(0, 4)))
        ter.z[r0:r1 + 1, c0:c1 + 1] -= rng.uniform(0.0, 0.5, size=(r1 - r0 + 1, c1 - c0 + 1))
        ter.update_derivatives((r0, r1), (c0, c1))
        full = Terrain(z=ter.z.copy(), x0=0.0, y0=0.0, dx=2.0, dy=3.0)
        assert np.array_equal(ter.derivs, full.derivs), (r0, r1, c0, c1)
        checked += 1
    assert checked == 40
    # the lowered cells changed the derivatives (the check above compared moving values)
    assert not np.array_equal(ter.derivs[1], Terrain(z=z, x0=0.0, y0=0.0, dx=2.0, dy=3.0).derivs[1])
