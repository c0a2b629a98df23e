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


def johnsons_landing():
    cell = 10.0
    nx, ny = 230, 150
    x0, ytop = 505000.0, 5560000.0  # NAD83 / UTM 11N
    X, Y = np.meshgrid((np.arange(nx) + 0.5) * cell, ytop - (np.arange(ny) + 0.5) * cell - (ytop - 1500.0))
    # path: upper channel from (100, 1250) heading +x for 900 m, a 70 deg bend to the right
    # (radius 250 m), a mid channel 500 m, then the bench.
    R = 250.0
    p0 = np.array([100.0, 1250.0])
    L1, L2 = 900.0, 500.0
    turn = math.radians(70.0)
    c = p0 + np.array([L1, -R])  # bend centre (turning right, toward -y)
    # along-path distance s and signed offset d of every cell from the path
    s = np.full(X.shape, np.inf)
    d = np.full(X.shape, np.inf)
    # segment 1
    t1 = np.clip(X - p0[0], 0, L1)
    d1 = np.hypot(X - (p0[0] + t1), Y - p0[1])
    m = d1 < np.abs(d)
    s[m], d[m] = t1[m], d1[m]
    # arc
    ang = np.arctan2(Y - c[1], X - c[0])  # starts at +90 deg, goes clockwise to 90-70 deg
    a0 = math.pi / 2
    aa = np.clip(a0 - ang, 0, turn)
    px = c[0] + R * np.cos(a0 - aa)
    py = c[1] + R * np.sin(a0 - aa)
    da = np.hypot(X - px, Y - py)
    m = da < d
    s[m], d[m] = L1 + R * aa[m], da[m]
    # segment 2 and the bench beyond it
    e = np.array([math.cos(-turn), math.sin(-turn)])
    q0 = np.array([c[0] + R * math.cos(a0 - turn), c[1] + R * math.sin(a0 - turn)])
    t2 = np.clip((X - q0[0]) * e[0] + (Y - q0[1]) * e[1], 0, 2000.0)
    d2 = np.hypot(X - (q0[0] + t2 * e[0]), Y - (q0[1] + t2 * e[1]))
    m = d2 < d
    s[m], d[m] = L1 + R * turn + t2[m], d2[m]
    Lb = L1 + R * turn  # start of the mid channel
    Lc = Lb + L2  # start of the bench
    ss = np.linspace(0, s.max() + 10, 4000)
    sl = np.where(ss < Lb, math.tan(math.radians(32.0)), np.where(ss < Lc, math.tan(math.radians(20.0)),
                                                                   math.tan(math.radians(4.0))))
    zs = np.concatenate(([0.0], np.cumsum(sl[:-1] * np.diff(ss))))
    zprof = np.interp(s, ss, zs.max() - zs)
    half = np.where(s < Lc, 40.0, 300.0)  # channel half-width; the bench is wide
    depth = np.where(s < Lc, 25.0, 3.0)
    cut = depth * np.clip(1.0 - d / half, 0.0, None)
    walls = 0.35 * np.clip(d - half, 0.0, None)  # valley sides rise beyond the channel
    z = zprof + walls - cut + 100.0
    _write(HERE / "johnsons_landing_like_dtm.tif", z, x0, ytop, cell, "EPSG:26911")
    rel = np.zeros_like(z)
    box = (s > 20) & (s < 320) & (d < 30)
    rel[box] = _uniform_thickness(z, box, cell, 320000.0)
    _write(HERE / "johnsons_landing_like_release.tif", rel, x0, ytop, cell, "EPSG:26911")
    zones = np.where(s < Lb, 1, np.where(s < Lc, 2, 3)).astype(np.float32)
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
    yu_tung()
    yu_tung_observed()
    johnsons_landing()
    print("written:", sorted(p.name for p in HERE.glob("*.tif")))
