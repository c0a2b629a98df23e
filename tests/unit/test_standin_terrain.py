"""The Johnsons Landing-like stand-in DTM (scenarios/data/make_standins.py) has no seams.

The steepest slopes the stand-in is designed with are its channel's banks: 25 m deep over the
40 m half-width across a 32 deg floor, |grad Z| = hypot(25/40, tan 32 deg) = 0.88; the valley
sides (0.35 across) and the bend (the along-path coordinate's gradient R / (R - d) inside the
250 m radius, blended where two stretches of the path are equally near) stay below that x 1.7.
So the shipped DTM must have max |grad Z| (central differences, np.gradient) below 1.5, and no
step between 4- or 8-neighbouring cells above 1.5 x their distance (15 m, 21 m at 10 m cells).
The nearest-segment construction it replaces failed both: |grad Z| up to 101.9 (309 cells
above 5) and steps of up to 919 m between neighbouring cells.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rasterio

DATA = Path(__file__).resolve().parents[2] / "scenarios" / "data"
BOUND = 1.5


def _read(name):
    with rasterio.open(DATA / name) as ds:
        return ds.read(1).astype(np.float64), ds.transform, ds.crs, ds.shape


def test_johnsons_dtm_has_no_seams():
    z, tr, crs, shape = _read("johnsons_landing_like_dtm.tif")
    cell = tr.a
    assert (shape, cell, -tr.e, tr.c, tr.f, crs.to_epsg()) == ((150, 230), 10.0, 10.0, 505000.0, 5560000.0, 26911)
    gy, gx = np.gradient(z, cell)
    g = np.hypot(gx, gy)
    assert g.max() < BOUND, (g.max(), int((g > 5).sum()))
    for step, dist in ((np.abs(np.diff(z, axis=0)), cell), (np.abs(np.diff(z, axis=1)), cell),
                       (np.abs(z[1:, 1:] - z[:-1, :-1]), cell * math.sqrt(2)),
                       (np.abs(z[1:, :-1] - z[:-1, 1:]), cell * math.sqrt(2))):
        assert step.max() <= BOUND * dist, (step.max(), dist)


def test_johnsons_release_and_zones_keep_their_design():
    """The release: 320,000 m3 (sum of cell area x normal thickness / cos theta, make_standins.py's
    _uniform_thickness; float32 rounding, rtol 1e-5) on the 300 m x 60 m head of the upper
    channel (s 20-320 m, |d| < 30 m: 180 cells of 10 m, thickness uniform); the zones: only ids
    1, 2, 3, with the release in zone 1 and each of the three reached down the channel's axis in
    order (upper channel, mid channel, bench)."""
    z, tr, _, _ = _read("johnsons_landing_like_dtm.tif")
    rel, *_ = _read("johnsons_landing_like_release.tif")
    zones, *_ = _read("johnsons_landing_like_zones.tif")
    cell = tr.a
    gy, gx = np.gradient(z, cell)
    vol = float((cell * cell * rel * np.sqrt(1.0 + gx ** 2 + gy ** 2)).sum())
    assert math.isclose(vol, 320000.0, rel_tol=1e-5), vol
    box = rel > 0
    assert box.sum() == 180 and np.ptp(rel[box]) < 1e-4 * rel[box].max()
    assert set(np.unique(zones)) == {1.0, 2.0, 3.0} and (zones[box] == 1).all()
    # down the axis: the upper channel along y = 1250 m (row 24/25), the bend, then 20 deg SE
    c = np.array([1000.0, 1000.0])
    q0 = c + 250.0 * np.array([math.cos(math.radians(20)), math.sin(math.radians(20))])
    e = np.array([math.cos(math.radians(-70)), math.sin(math.radians(-70))])
    along = [np.array([x, 1250.0]) for x in range(150, 1000, 50)]
    along += [c + 250.0 * np.array([math.cos(math.radians(90 - a)), math.sin(math.radians(90 - a))]) for a in range(0, 70, 10)]
    along += [q0 + t * e for t in range(0, 1100, 50)]
    ids = [zones[int((1500.0 - p[1]) // cell), int(p[0] // cell)] for p in along if 0 <= p[1] < 1500.0]
    assert ids == sorted(ids) and ids[0] == 1 and ids[-1] == 3
