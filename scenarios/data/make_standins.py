"""Synthetic stand-ins for the thesis's real cases (the real DTMs are not public).

    python scenarios/data/make_standins.py     # rewrites the GeoTIFFs beside this file

* Yu Tung Road-like (Hong Kong 2008): a channelized hillside on a 325 x 88 grid at 2 m
  (650 m x 176 m), EPSG:2326; a V-shaped channel 3 m deep down the middle, slopes from 26 deg at
  the top to 2 deg at the toe; a ~3000 m3 release at the head; 0.05 m of erodible bed in the
  channel between 50 and 500 m.
  yu_tung_like_observed.gpkg: a stand-in observed event (affected area to the nominal 450 m
  runout, thalweg) for the calibration of scenarios/yu_tung_road_like_calibrated.toml.
* Johnsons Landing-like (BC 2012): a steep channel (~32 deg) with a 70 deg bend to the right,
  a mid channel (~20 deg), then a bench (~4 deg), on 10 m cells, EPSG:26911; a ~320,000 m3
  release at the head. A zone raster marks the upper channel (1), mid channel (2) and bench (3)
  for the deposit-volume report.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rasterio
from affine import Affine

HERE = Path(__file__).resolve().parent


def _write(path, arr, x0, ytop, cell, crs, nodata=None):
    prof = dict(driver="GTiff", width=arr.shape[1], height=arr.shape[0], count=1, dtype="float32",
                crs=crs, transform=Affine(cell, 0, x0, 0, -cell, ytop), compress="deflate", tiled=True,
                blockxsize=256 if arr.shape[1] >= 256 else 16 * max(1, arr.shape[1] // 16),
                blockysize=16)
    if nodata is not None:
        prof["nodata"] = nodata
    with rasterio.open(path, "w", **prof) as ds:
        ds.write(arr.astype(np.float32), 1)


def _uniform_thickness(z, box, cell, volume):
    """Normal thickness t over ``box`` such that the released volume sum(A t / cos) = volume."""
    zy, zx = np.gradient(z, cell)
    cos = 1.0 / np.sqrt(1.0 + zx ** 2 + zy ** 2)
    return volume / float((cell * cell / cos[box]).sum())


def yu_tung():
    nx, ny, cell = 325, 88, 2.0
    x0, ytop = 835000.0, 815176.0  # Hong Kong 1980 Grid, plausible coordinates
    xs = (np.arange(nx) + 0.5) * cell  # along the slope, 0 at the top
    ys = (np.arange(ny) + 0.5) * cell - 88.0  # across, channel at 0 (north-up rows below)
    # slope angle decreasing linearly from 26 to 2 deg along the 650 m
    ang = np.radians(26.0 - 24.0 * xs / xs[-1])
    z_prof = np.concatenate(([0.0], np.cumsum(np.tan(ang[:-1]) * cell)))
    z_prof = z_prof[-1] - z_prof + 20.0
    Y = ys[::-1][:, None]  # north-up rows
    cut = 3.0 * np.clip(1.0 - np.abs(Y) / 15.0, 0.0, None)  # V channel, 30 m wide, 3 m deep
    flanks = 0.05 * np.abs(Y)  # the hillside rises gently away from the channel
    z = z_prof[None, :] - cut + flanks
    _write(HERE / "yu_tung_like_dtm.tif", z, x0, ytop, cell, "EPSG:2326")
    rel = np.zeros_like(z)
    X = xs[None, :]
    box = (X > 10) & (X < 50) & (np.abs(Y) < 14)
    rel[box] = _uniform_thickness(z, box, cell, 3000.0)  # normal thickness
    _write(HERE / "yu_tung_like_release.tif", rel, x0, ytop, cell, "EPSG:2326")
    ero = np.where((np.abs(Y) < 10) & (X > 50) & (X < 500), 0.05, 0.0)
    _write(HERE / "yu_tung_like_erodible.tif", ero, x0, ytop, cell, "EPSG:2326")


def _path_frame(X, Y, pts, sp, alpha=0.5, chunk=4000):
    """The distance ``d`` of every cell from a densely sampled centreline (points ``pts``, along-path
    coordinate ``sp``) and a continuous along-path coordinate ``s``: the mean of ``sp`` weighted by
    exp(-(|P - q| - d) / (alpha d)). Near the path the weights are symmetric about the nearest
    point, so s is its along-path coordinate (the projection); where two stretches of the path are
    about equally near (the inside of the bend, the ground between the upper and the mid channel)
    s blends theirs over a width ~ alpha d instead of jumping, as a nearest-segment s does."""
    P = np.column_stack([X.ravel(), Y.ravel()])
    d = np.empty(len(P))
    s = np.empty(len(P))
    for a in range(0, len(P), chunk):
        D = np.hypot(P[a:a + chunk, 0:1] - pts[None, :, 0], P[a:a + chunk, 1:2] - pts[None, :, 1])
        dm = D.min(axis=1)
        w = np.exp(-(D - dm[:, None]) / (alpha * np.maximum(dm, 1.0))[:, None])
        d[a:a + chunk] = dm
        s[a:a + chunk] = (w * sp[None, :]).sum(axis=1) / w.sum(axis=1)
    return s.reshape(X.shape), d.reshape(X.shape)


JL_GRAD_BOUND = 1.5  # max |grad Z| of the Johnsons stand-in (johnsons_landing_check)


def johnsons_landing_surface():
    """The Johnsons Landing-like stand-in: (z, release thickness, zones, transform origin, cell).

    The centreline: an upper channel from (100, 1250) m heading +x for 900 m (continued 300 m
    upslope, so that the head has no end), a 70 deg bend to the right (radius 250 m), a mid channel
    500 m at 20 deg, then the bench at 4 deg (the centreline runs on 1500 m past the mid channel).
    The floor's profile follows the along-path coordinate s (_path_frame: continuous, so Z has no
    seams); a V channel 80 m wide and 25 m deep, whose valley sides rise at 0.35 beyond it, widens
    over the first 200 m of the bench (a half cosine in s) to 600 m and 3 m deep."""
    cell = 10.0
    nx, ny = 230, 150
    x0, ytop = 505000.0, 5560000.0  # NAD83 / UTM 11N
    X, Y = np.meshgrid((np.arange(nx) + 0.5) * cell, ytop - (np.arange(ny) + 0.5) * cell - (ytop - 1500.0))
    R = 250.0
    p0 = np.array([100.0, 1250.0])
    L1, L2 = 900.0, 500.0
    turn = math.radians(70.0)
    c = p0 + np.array([L1, -R])  # bend centre (turning right, toward -y)
    ds = 2.0  # centreline sampling
    s1 = np.arange(-300.0, L1, ds)
    seg1 = np.column_stack([p0[0] + s1, np.full_like(s1, p0[1])])
    aa = np.arange(0.0, R * turn, ds) / R  # arc: from +90 deg clockwise to 90 - 70 deg about c
    arc = np.column_stack([c[0] + R * np.cos(math.pi / 2 - aa), c[1] + R * np.sin(math.pi / 2 - aa)])
    e = np.array([math.cos(-turn), math.sin(-turn)])
    q0 = c + R * np.array([math.cos(math.pi / 2 - turn), math.sin(math.pi / 2 - turn)])
    t2 = np.arange(0.0, 2000.0 + ds, ds)
    seg2 = q0[None, :] + t2[:, None] * e[None, :]
    pts = np.vstack([seg1, arc, seg2])
    sp = np.concatenate([s1, L1 + R * aa, L1 + R * turn + t2])
    s, d = _path_frame(X, Y, pts, sp)
    Lb = L1 + R * turn  # start of the mid channel
    Lc = Lb + L2  # start of the bench
    t32, t20, t4 = (math.tan(math.radians(a)) for a in (32.0, 20.0, 4.0))

    def drop(s):  # the floor's fall from s = 0
        return t32 * np.minimum(s, Lb) + t20 * np.clip(s - Lb, 0.0, L2) + t4 * np.maximum(s - Lc, 0.0)

    zprof = 100.0 + drop(float(s.max()) + 10.0) - drop(s)  # the floor 100 m up 10 m past the lowest cell
    b = 0.5 - 0.5 * np.cos(math.pi * np.clip((s - Lc) / 200.0, 0.0, 1.0))  # mid channel -> bench
    half = 40.0 + (300.0 - 40.0) * b  # channel half-width; the bench is wide
    depth = 25.0 + (3.0 - 25.0) * b
    cut = depth * np.clip(1.0 - d / half, 0.0, None)
    walls = 0.35 * np.clip(d - half, 0.0, None)  # valley sides rise beyond the channel
    z = zprof + walls - cut
    rel = np.zeros_like(z)
    box = (s > 20) & (s < 320) & (d < 30)
    rel[box] = _uniform_thickness(z, box, cell, 320000.0)
    zones = np.where(s < Lb, 1, np.where(s < Lc, 2, 3)).astype(np.float32)
    return z, rel, zones, (x0, ytop), cell


def johnsons_landing_check(z, cell, bound=JL_GRAD_BOUND):
    """(max |grad Z|, max step between 4- and 8-neighbours); raises if |grad Z| >= bound or a
    step exceeds bound x the neighbours' distance. The steepest designed slopes are the channel's
    banks (25 m over 40 m across a 32 deg floor: |grad Z| = hypot(0.625, 0.625) = 0.88); a
    nearest-segment along-path distance made seams of |grad Z| up to ~100 (steps of 919 m)."""
    gy, gx = np.gradient(z.astype(np.float64), cell)
    g = float(np.hypot(gx, gy).max())
    steps = [(np.abs(np.diff(z, axis=0)).max(), cell), (np.abs(np.diff(z, axis=1)).max(), cell),
             (np.abs(z[1:, 1:] - z[:-1, :-1]).max(), cell * math.sqrt(2.0)),
             (np.abs(z[1:, :-1] - z[:-1, 1:]).max(), cell * math.sqrt(2.0))]
    worst = max(st / dist for st, dist in steps)
    if g >= bound or worst > bound:
        raise ValueError(f"Johnsons stand-in: max |grad Z| {g:.2f}, max step / distance {worst:.2f} (bound {bound})")
    return g, float(max(st for st, _ in steps))


def johnsons_landing():
    z, rel, zones, (x0, ytop), cell = johnsons_landing_surface()
    johnsons_landing_check(z, cell)
    _write(HERE / "johnsons_landing_like_dtm.tif", z, x0, ytop, cell, "EPSG:26911")
    _write(HERE / "johnsons_landing_like_release.tif", rel, x0, ytop, cell, "EPSG:26911")
    _write(HERE / "johnsons_landing_like_zones.tif", zones, x0, ytop, cell, "EPSG:26911")


def yu_tung_observed():
    """A stand-in observed event for the Yu Tung Road-like case (the thesis's nominal 450 m
    runout): the affected area, the channel (|y| <= 15 m) from 10 m below the top to 500 m
    (50 m is the release's downslope edge, + 450 m), and the thalweg down the channel axis, as two
    layers of a GeoPackage (EPSG:2326)."""
    import pyogrio.raw
    import shapely

    x0, yc = 835000.0, 815176.0 - 88.0  # the channel axis (y = 0 of yu_tung())
    area = shapely.box(x0 + 10.0, yc - 15.0, x0 + 500.0, yc + 15.0)
    line = shapely.LineString([(x0, yc), (x0 + 650.0, yc)])
    path = HERE / "yu_tung_like_observed.gpkg"
    path.unlink(missing_ok=True)
    for layer, geom, gtype in (("affected_area", area, "Polygon"), ("thalweg", line, "LineString")):
        pyogrio.raw.write(path, np.array([shapely.to_wkb(geom)], dtype=object), field_data=[], fields=[],
                          geometry_type=gtype, crs="EPSG:2326", driver="GPKG", layer=layer)


if __name__ == "__main__":
    import sys

    which = set(sys.argv[1:]) or {"yu_tung", "johnsons"}  # e.g. `make_standins.py johnsons`
    if "yu_tung" in which:
        yu_tung()
        yu_tung_observed()
    if "johnsons" in which:
        johnsons_landing()
    print("written:", sorted(p.name for p in HERE.glob("*.tif")))
