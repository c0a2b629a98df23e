"""Small GeoTIFF/GeoJSON inputs for the service tests (written with rasterio)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import rasterio
from rasterio.transform import from_origin

CRS = "EPSG:32633"
X0, Y0 = 500_000.0, 5_100_000.0  # top-left corner (UTM 33N)
CELL = 2.0
NX, NY = 60, 30

SCENARIO = {
    "scenario": {"name": "t", "end_time": 3.0, "output_interval": 0.5, "dimension": 2},
    "release": {"solid_fraction": 0.6, "p_rel": 0.0},
    "material": {"rho_s": 2700.0, "rho_w": 1000.0},
    "model": {"rheology": {"law": "voellmy", "mu": 0.2, "xi": 500.0}, "pore_pressure": {"model": "none"}},
    "numerics": {"fidelity": "screening", "particles": 200},
}


def write_dtm(path: Path, slope_deg: float = 25.0, crs: str | None = CRS, nx: int = NX, ny: int = NY) -> Path:
    """nx x ny cells (default 60 x 30) at 2 m: a plane descending toward +x."""
    x = (np.arange(nx) + 0.5) * CELL
    z = 500.0 - x * math.tan(math.radians(slope_deg))
    arr = np.repeat(z[None, :], ny, axis=0).astype("float32")
    prof = {"driver": "GTiff", "width": nx, "height": ny, "count": 1, "dtype": "float32",
            "transform": from_origin(X0, Y0, CELL, CELL), "nodata": -9999.0}
    if crs:
        prof["crs"] = crs
    with rasterio.open(path, "w", **prof) as dst:
        dst.write(arr, 1)
    return path


def write_release(path: Path, x_off: float = 10.0, y_off: float = 20.0, size: float = 10.0,
                  thickness: float = 1.0, crs: str = CRS, cell: float = 1.0) -> Path:
    """A size x size m square of ``thickness`` m, its top-left ``x_off`` east, ``y_off`` south of the DTM's."""
    n = int(round(size / cell))
    arr = np.full((n, n), thickness, dtype="float32")
    left, top = X0 + x_off, Y0 - y_off
    if crs != CRS:  # same square, corner reprojected (north-up grid in the other CRS)
        from rasterio.warp import transform as tr

        xs, ys = tr(CRS, crs, [left, left + size], [top, top - size])
        left, top = xs[0], ys[0]
        cell_x = (xs[1] - xs[0]) / n
        cell_y = (ys[0] - ys[1]) / n
        transform = rasterio.transform.from_origin(left, top, cell_x, cell_y)
    else:
        transform = from_origin(left, top, cell, cell)
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32",
                       crs=crs, transform=transform, nodata=0.0) as dst:
        dst.write(arr, 1)
    return path


def write_release_geojson(path: Path, thickness: float | None = 1.0) -> Path:
    """The release square as a WGS 84 GeoJSON polygon."""
    from rasterio.warp import transform as tr

    left, top = X0 + 10.0, Y0 - 20.0
    xs = [left, left + 10, left + 10, left, left]
    ys = [top, top, top - 10, top - 10, top]
    lon, lat = tr(CRS, "EPSG:4326", xs, ys)
    props = {} if thickness is None else {"thickness": thickness}
    gj = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": props,
         "geometry": {"type": "Polygon", "coordinates": [list(map(list, zip(lon, lat, strict=True)))]}}]}
    path.write_text(json.dumps(gj))
    return path


def write_sparse(path: Path, nx: int, ny: int, crs: str = CRS, cell: float = 1.0) -> Path:
    """A tiled GeoTIFF declaring nx x ny float32 cells with no block written (a few KB on disk)."""
    with rasterio.open(path, "w", driver="GTiff", width=nx, height=ny, count=1, dtype="float32", crs=crs,
                       transform=from_origin(X0, Y0, cell, cell), tiled=True, blockxsize=256, blockysize=256,
                       sparse_ok=True, nodata=0.0):
        pass
    return path
