"""Small real-format GIS files for the tests: ESRI ASCII grids with .prj, Shapefiles, GeoPackages,
GeoJSON, FlatGeobuf, zipped Shapefiles (written through GDAL, as analysts' tools write them).

The DTM is a plane in EPSG:31287 (MGI / Austria Lambert) descending toward +x: NX x NY cells of
CELL m, lower-left corner (X0, Y0).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import rasterio
import rasterio.shutil
import rasterio.warp
import shapely
from affine import Affine
from pyogrio.raw import write as ogr_write

CRS = "EPSG:31287"
X0, Y0 = 400000.0, 300000.0
CELL = 2.0
NX, NY = 60, 30
SLOPE = 0.5  # dz/dx


def dtm_array() -> np.ndarray:
    """North-up elevations: a plane z = SLOPE * (x_end - x)."""
    xs = X0 + CELL * (np.arange(NX) + 0.5)
    z = SLOPE * (X0 + NX * CELL - xs)
    return np.tile(z, (NY, 1))


def write_raster(path: Path, arr: np.ndarray, crs: str | None = CRS, driver: str = "GTiff",
                 x0: float = X0, y_top: float = Y0 + NY * CELL, cell: float = CELL) -> Path:
    """A raster through GDAL; AAIGrid (ESRI ASCII) goes through a GeoTIFF copy, as gdal_translate does,
    and writes its .prj where a CRS is given."""
    prof = dict(width=arr.shape[1], height=arr.shape[0], count=1, dtype="float32",
                transform=Affine(cell, 0, x0, 0, -cell, y_top), nodata=-9999.0)
    if crs:
        prof["crs"] = crs
    if driver == "GTiff":
        with rasterio.open(path, "w", driver="GTiff", **prof) as ds:
            ds.write(arr.astype(np.float32), 1)
        return path
    tmp = path.with_suffix(".tmp.tif")
    write_raster(tmp, arr, crs, "GTiff", x0, y_top, cell)
    with rasterio.open(tmp) as src:
        rasterio.shutil.copy(src, path, driver=driver)
    tmp.unlink()
    return path


def rect(x0: float, y0: float, x1: float, y1: float):
    return shapely.box(x0, y0, x1, y1)


def write_vector(path: Path, geoms: list, attrs: dict | None = None, crs: str | None = CRS,
                 driver: str | None = None, layer: str | None = None, append: bool = False) -> Path:
    attrs = attrs or {}
    wkb = np.array([shapely.to_wkb(g) for g in geoms], dtype=object)
    gtype = geoms[0].geom_type
    if driver is None:
        driver = {".shp": "ESRI Shapefile", ".gpkg": "GPKG", ".geojson": "GeoJSON", ".fgb": "FlatGeobuf"}[path.suffix]
    kw = {"layer": layer} if layer else {}
    ogr_write(path, wkb, field_data=[np.asarray(v) for v in attrs.values()], fields=list(attrs),
              geometry_type=gtype, crs=crs, driver=driver, append=append, **kw)
    return path


def write_geojson_plain(path: Path, geoms: list, props: list[dict] | None = None) -> Path:
    """A GeoJSON written by hand, without a ``crs`` member (coordinates as given)."""
    props = props or [{} for _ in geoms]
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": p, "geometry": json.loads(shapely.to_geojson(g))}
        for g, p in zip(geoms, props, strict=True)]}
    path.write_text(json.dumps(fc))
    return path


def zip_shapefile(shp: Path, dest: Path, drop: tuple[str, ...] = ()) -> Path:
    with zipfile.ZipFile(dest, "w") as z:
        for ext in (".shp", ".shx", ".dbf", ".prj", ".cpg"):
            f = shp.with_suffix(ext)
            if f.exists() and ext not in drop:
                z.write(f, f.name)
    return dest


SCENARIO = """
[scenario]
name = "gis"
end_time = {end}
output_interval = 0.5
dimension = 2
[terrain]
dtm = "{dtm}"
{terrain}
[release]
{release}
[model]
rheology = {{ law = "voellmy", mu = 0.3, xi = 500.0 }}
pore_pressure = {{ model = "none" }}
[numerics]
fidelity = "screening"
spacing = 2.0
{extra}
"""


def scenario(tmp: Path, dtm: str, release: str, terrain: str = "", extra: str = "", end: float = 2.0) -> Path:
    p = tmp / "scn.toml"
    p.write_text(SCENARIO.format(dtm=dtm, release=release, terrain=terrain, extra=extra, end=end))
    return p
