"""Inputs in the formats analysts hold them: any raster GDAL reads, vector files through pyogrio.

Rasters (GeoTIFF, ESRI ASCII grid with its ``.prj``, ...) are opened by ``engine.io`` through
GDAL, their CRS resolved by ``engine.crs`` (``crs_of_raster``: ``terrain.crs`` / ``release.crs``
assigned to a raster that has none, refused where it has another); the layer points one way,
``engine.crs`` <- ``engine.io`` <- this module. Vector files (Shapefile,
GeoPackage with a ``layer``, GeoJSON, FlatGeobuf, any of them zipped) are read with pyogrio,
checked (layer, geometry type, CRS, attributes), reprojected to the DTM's CRS and rasterized
on the DTM grid south-up, as ``engine.io`` hands rasters to the numerics.

Every error is an ``InputRasterError`` or ``ScenarioError`` naming the scenario key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.crs import crs_name as _name
from engine.crs import crs_of_raster, parse_crs  # noqa: F401 - engine.gis's public names too
from engine.errors import InputRasterError, ScenarioError
from engine.io import read_to_grid, transform_of
from engine.terrain import Terrain

VECTOR_SUFFIXES = {".shp", ".gpkg", ".geojson", ".json", ".fgb", ".zip", ".gml", ".kml", ".sqlite"}
POLYGONS = ("Polygon", "MultiPolygon")
LINES = ("LineString", "MultiLineString")


def is_vector(path: Path | str) -> bool:
    """A vector file (by its suffix; anything else is read as a raster)."""
    return Path(path).suffix.lower() in VECTOR_SUFFIXES


# --------------------------------------------------------------------------- vectors
@dataclass
class Vector:
    """Features of one layer in the DTM's CRS: GeoJSON-like geometries and their attributes."""

    geoms: list[dict]
    props: list[dict]
    fields: list[str]
    crs: str
    warnings: list[str] = field(default_factory=list)


def _looks_geographic(bounds) -> bool:
    x0, y0, x1, y1 = bounds
    return -180.0 <= x0 <= x1 <= 180.0 and -90.0 <= y0 <= y1 <= 90.0


def read_vector(path: Path, ter: Terrain, field: str, kinds: tuple[str, ...] = POLYGONS,
                layer: str | None = None, crs: str | None = None, key: str | None = None) -> Vector:
    """One layer of a vector file, checked and reprojected to the terrain's CRS.

    ``field``: the scenario key of the file (named in errors); ``key``: the section whose
    ``layer`` / ``crs`` keys apply (default ``field``'s parent). A file without a CRS (a
    Shapefile without its ``.prj``) takes ``crs``; a GeoJSON (WGS 84 by RFC 7946) whose
    coordinates cannot be longitudes and latitudes takes ``crs`` or the DTM's CRS, with a warning.
    """
    import pyogrio
    import shapely
    from pyogrio.errors import DataLayerError, DataSourceError

    from engine.crs import load_rasterio

    load_rasterio()
    from rasterio.crs import CRS
    from rasterio.warp import transform_geom

    from engine.vector_files import check_driver, open_vector, scrub, zipped_geojson

    key = key or field.rsplit(".", 1)[0]
    p = Path(path)
    vf = open_vector(p, field, layer)
    if vf.driver == "GeoJSON":
        _check_geojson_crs(zipped_geojson(vf) or Path(vf.gdal_path).read_bytes(), f"{key}.crs")
    if vf.layer_hint is not None:
        layer = vf.layer_hint  # the zip's member picked by its stem
    try:
        layers = [str(n) for n, _ in pyogrio.list_layers(vf.gdal_path)]
        if not layers:
            raise InputRasterError("the file holds no layer", field=field)
        if layer is None and len(layers) > 1:
            shown = ", ".join(_clip(n) for n in layers[:20]) + (" ..." if len(layers) > 20 else "")
            raise ScenarioError(f"{vf.name} holds {len(layers)} layers ({shown}): pick one with "
                                f"{key}.layer", field=f"{key}.layer")
        if layer is not None and layer not in layers:
            shown = ", ".join(_clip(n) for n in layers[:20]) + (" ..." if len(layers) > 20 else "")
            raise ScenarioError(f"no layer {_clip(layer)!r} in {vf.name}; its layers: {shown}",
                                field=f"{key}.layer")
        check_driver(vf, pyogrio.read_info(vf.gdal_path, layer=layer).get("driver"), field)
    except (DataSourceError, DataLayerError, OSError) as e:
        raise InputRasterError(f"not a readable vector file ({scrub(_short(e), vf)})", field=field) from None
    try:
        meta, _, wkb, data = pyogrio.raw.read(vf.gdal_path, layer=layer)
    except (DataSourceError, DataLayerError, OSError, ValueError) as e:
        raise InputRasterError(f"cannot read the features ({scrub(_short(e), vf)})", field=field) from None
    lname = layer or layers[0]
    geoms = shapely.from_wkb(wkb) if len(wkb) else np.array([], dtype=object)
    keep = [i for i, g in enumerate(geoms) if g is not None and not g.is_empty]
    if not keep:
        raise InputRasterError(f"layer {_clip(lname)!r} of {vf.name} is empty (no feature with a geometry)", field=field)
    for i in keep:
        gt = geoms[i].geom_type
        if gt not in kinds:
            want = "polygons" if kinds == POLYGONS else "lines" if kinds == LINES else ", ".join(kinds)
            raise InputRasterError(f"feature {i} of layer {_clip(lname)!r} is a {gt}; {want} are needed", field=field)
    fields = [str(f) for f in meta["fields"]]
    props = [{f: _py(data[j][i]) for j, f in enumerate(fields)} for i in keep]
    warnings: list[str] = []
    src = CRS.from_user_input(meta["crs"]) if meta.get("crs") else None
    dst = CRS.from_user_input(ter.crs)
    given = parse_crs(crs, f"{key}.crs") if crs is not None else None
    bounds = shapely.total_bounds(geoms[keep])
    geojson_default = (src is not None and src.to_epsg() == 4326 and
                       vf.driver == "GeoJSON")
    if src is None:
        if given is None:
            raise InputRasterError(f"{vf.name} has no CRS (a Shapefile needs its .prj beside it): add it, "
                                   f"or give {key}.crs", field=field)
        src = given
    elif geojson_default and not _looks_geographic(bounds):
        if given is not None:
            src = given
        else:
            src = dst
            warnings.append(f"{field}: the GeoJSON's coordinates ({bounds[0]:.6g}, {bounds[1]:.6g}) cannot be "
                            f"WGS 84 longitudes and latitudes: taken as the DTM's CRS {_name(dst)} "
                            f"(give {key}.crs to say otherwise)")
    elif given is not None and _name(given) != _name(src) and given != src:
        raise InputRasterError(f"the file's CRS {_name(src)} differs from {key}.crs = {crs!r}; leave "
                               f"{key}.crs out or reproject the file", field=field)
    out = []
    for i in keep:
        g = shapely.geometry.mapping(geoms[i])
        if src != dst:
            try:
                g = transform_geom(src, dst, g)
            except Exception as e:  # noqa: BLE001 - PROJ errors of coordinates out of the CRS's range
                raise InputRasterError(f"cannot reproject feature {i} from {_name(src)} to the DTM's CRS "
                                       f"{_name(dst)} ({scrub(_short(e))})", field=field) from None
            if not _finite(g):
                raise InputRasterError(f"feature {i} does not reproject from {_name(src)} to the DTM's CRS "
                                       f"{_name(dst)} (coordinates out of range)", field=field)
        out.append(g)
    return Vector(out, props, fields, _name(src), warnings)


def check_vector_sizes(scn, base_dir: Path | str | None, max_features: tuple[int, str] | None,
                       max_vertices: tuple[int, str] | None) -> None:
    """Every vector file the scenario names, held to the feature and vertex limits (each
    ``(count, name)``) from its header and size (``vector_files.check_counts``), before any
    geometry is read; ``InputTooLarge`` naming the scenario key above one."""
    from engine.config import input_paths
    from engine.vector_files import check_counts, open_vector

    for where, value in input_paths(scn):
        if not is_vector(value):
            continue
        key = where.removesuffix(".file")
        sec, name = key.split(".", 1)
        if key in ("release.polygon", "observed.polygon"):
            layer = getattr(scn, sec).layer
        else:
            layer = getattr(getattr(getattr(scn, sec), name), "layer", None)
        p = Path(value)
        if not p.is_absolute() and base_dir is not None:
            p = Path(base_dir) / p
        check_counts(open_vector(p, key, layer), key, max_features, max_vertices)


def _check_geojson_crs(text: bytes, field: str) -> None:
    """A legacy GeoJSON ``crs`` member may only name a CRS in a form of ``engine.crs_text``:
    GDAL would follow a ``link`` to a file or URL."""
    import json

    try:
        gj = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputRasterError(f"not valid GeoJSON ({type(e).__name__} at position {getattr(e, 'pos', '?')})",
                               field=field) from None
    c = gj.get("crs") if isinstance(gj, dict) else None
    if c is None:
        return
    from engine.crs_text import HELP, classify

    name = (c.get("properties") or {}).get("name") if isinstance(c, dict) else None
    if not (isinstance(c, dict) and c.get("type") == "name" and isinstance(name, str)):
        raise InputRasterError("the GeoJSON's crs member must be {\"type\": \"name\", \"properties\": "
                               "{\"name\": ...}} (links and other forms are refused)", field=field)
    try:
        classify(name)
    except ValueError:
        raise InputRasterError(f"the GeoJSON's crs name is not a CRS: {HELP}", field=field) from None


def _clip(text: str, n: int = 40) -> str:
    """A name taken from the user's file, cut to ``n`` characters for an error message."""
    text = str(text)
    return text if len(text) <= n else text[:n] + "..."


def _short(e: Exception) -> str:
    s = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    return s[:300]


def _py(v):
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and math.isnan(v):
        return None
    return v


def _finite(g: dict) -> bool:
    arr = np.asarray(_flat(g["coordinates"]), dtype=float)
    return bool(np.isfinite(arr).all())


def _flat(c):
    if c and isinstance(c[0], (int, float)):
        return [c[:2]]
    out = []
    for x in c:
        out.extend(_flat(x))
    return out


def values_of(vec: Vector, field: str, attribute: str | None, value: float | None, attr_key: str,
              positive: bool = True) -> list[float]:
    """One value per feature: the ``attribute`` (key ``attr_key``) or the single ``value``;
    every value > 0 (``positive``) or >= 0."""
    out = []
    for i, pr in enumerate(vec.props):
        if attribute is not None:
            if attribute not in vec.fields:
                shown = ", ".join(_clip(f) for f in vec.fields[:20]) + (" ..." if len(vec.fields) > 20 else "")
                raise ScenarioError(f"no attribute {_clip(attribute)!r} in the layer; its attributes: "
                                    f"{shown or 'none'}", field=attr_key)
            v = pr.get(attribute)
            where = f"feature {i}: attribute {_clip(attribute)!r}"
        else:
            v = value
            where = attr_key
        # the value itself is never quoted: it is the file's content, not the scenario's
        kind = "empty" if v is None else f"a {type(v).__name__}"
        try:
            if isinstance(v, bool) or v is None:
                raise TypeError
            f = float(v)
        except (TypeError, ValueError):
            raise ScenarioError(f"{where} is {kind} that is not a number; a number is needed",
                                field=attr_key) from None
        if not math.isfinite(f) or (f <= 0 if positive else f < 0):
            raise ScenarioError(f"{where} must be a finite number {'> 0' if positive else '>= 0'}", field=attr_key)
        out.append(f)
    return out


def rasterize(vec: Vector, ter: Terrain, values: list[float]) -> np.ndarray:
    """Polygons burnt on the terrain grid (cell centres inside), south-up; 0 outside."""
    from engine.crs import load_rasterio

    load_rasterio()
    from rasterio.features import rasterize as rio_rasterize

    ny, nx = ter.z.shape
    shapes = list(zip(vec.geoms, values, strict=True))
    out = rio_rasterize(shapes, out_shape=(ny, nx), transform=transform_of(ter), fill=0.0, dtype="float64")
    return out[::-1].copy()


def segments(vec: Vector) -> list[tuple[float, float, float, float]]:
    """The straight segments (x0, y0, x1, y1) of line features (walls)."""
    out = []
    for g in vec.geoms:
        parts = [g["coordinates"]] if g["type"] == "LineString" else g["coordinates"]
        for line in parts:
            for a, b in zip(line[:-1], line[1:], strict=False):
                out.append((float(a[0]), float(a[1]), float(b[0]), float(b[1])))
    return out


def polyline(vec: Vector, field: str) -> np.ndarray:
    """The (n, 2) vertices of a single line (a thalweg)."""
    lines = []
    for g in vec.geoms:
        lines.extend([g["coordinates"]] if g["type"] == "LineString" else g["coordinates"])
    if len(lines) != 1:
        raise InputRasterError(f"one line is needed, the layer holds {len(lines)}", field=field)
    xy = np.asarray([c[:2] for c in lines[0]], dtype=float)
    if len(xy) < 2 or not np.hypot(*np.diff(xy, axis=0).T).sum() > 0:
        raise InputRasterError("the line has no length", field=field)
    return xy


# --------------------------------------------------------------------------- scenario keys
def release_grid(path: Path, ter: Terrain, rel, warnings: list[str]) -> tuple[np.ndarray, dict]:
    """``release.polygon`` rasterized, and what of it the DTM's extent leaves out (as
    ``engine.io.read_release_raster`` reports it, from the polygons' own areas).

    The thickness: ``release.thickness_field`` names the attribute on purpose; else
    ``release.thickness``, which wins over a ``thickness`` attribute of the file (AvaFrame's
    release files carry one) with a warning naming both; else that attribute, with a line
    saying so; else an error."""
    vec = read_vector(path, ter, "release.polygon", POLYGONS, rel.layer, rel.crs, key="release")
    warnings.extend(vec.warnings)
    has_attr = "thickness" in vec.fields and all(p.get("thickness") is not None for p in vec.props)
    if rel.thickness_field is not None:
        if rel.thickness is not None:
            raise ScenarioError("give one of release.thickness (one value for every polygon) or "
                                "release.thickness_field (each polygon's attribute), not both",
                                field="release.thickness")
        vals = values_of(vec, "release.polygon", rel.thickness_field, None, "release.thickness_field")
    elif rel.thickness is not None:
        vals = values_of(vec, "release.polygon", None, rel.thickness, "release.thickness")
        if has_attr:
            try:
                attr = values_of(vec, "release.polygon", "thickness", None, "release.polygon")
            except ScenarioError:
                attr = None
            what = f"holds {_values_text(attr)}" if attr else "is not a positive number everywhere"
            warnings.append(f"release.thickness = {rel.thickness:g} m is used for every polygon; the file's "
                            f"'thickness' attribute {what}, not used (set release.thickness_field = "
                            "\"thickness\" and leave release.thickness out to use it)")
    elif has_attr:
        vals = values_of(vec, "release.polygon", "thickness", None, "release.polygon")
        warnings.append(f"release thickness from the file's 'thickness' attribute: {_values_text(vals)} "
                        "(release.thickness not given)")
    else:
        raise ScenarioError("give release.thickness, or release.thickness_field naming the attribute "
                            "that holds the thickness", field="release.thickness")
    return rasterize(vec, ter, vals), _outside(vec, ter, vals)


def _values_text(vals: list[float]) -> str:
    lo, hi = min(vals), max(vals)
    n = len(vals)
    if lo == hi:
        return f"{lo:g} m" + (f" on all {n} polygons" if n > 1 else "")
    return f"{lo:g} to {hi:g} m over {n} polygons"


def _outside(vec: Vector, ter: Terrain, vals: list[float]) -> dict:
    """The polygons' volume (area x thickness) and the part outside the DTM's extent."""
    import shapely

    x0, x1, y0, y1 = ter.extent()
    box = shapely.box(x0, y0, x1, y1)
    vol = lost_v = lost_a = 0.0
    parts = []
    for g, v in zip(vec.geoms, vals, strict=True):
        poly = shapely.make_valid(shapely.geometry.shape(g))
        out = poly.difference(box)
        vol += poly.area * v
        if out.area > 0:
            lost_v += out.area * v
            lost_a += out.area
            parts.append(out)
    bbox = tuple(float(b) for b in shapely.total_bounds(parts)) if parts else None
    return {"volume": vol, "lost_volume": lost_v, "lost_area": lost_a, "lost_bbox": bbox}


def source_of(value) -> tuple[str, str | None, str | None, float | None, str | None]:
    """(file, layer, attribute, value, crs) of a zone given as a path or a ``{file, ...}`` table."""
    if isinstance(value, str):
        return value, None, None, None, None
    return value.file, value.layer, value.field, value.value, value.crs


def zone_grid(path: Path, value, ter: Terrain, key: str, default_attr: str | None,
              positive: bool, warnings: list[str]) -> np.ndarray:
    """A zone from polygons: each feature's ``field`` attribute (or ``default_attr`` where the
    layer has it), else ``value``, else 1 (permeable: inside drains)."""
    _, layer, attr, val, crs = source_of(value)
    vec = read_vector(path, ter, key, POLYGONS, layer, crs, key=key)
    warnings.extend(vec.warnings)
    if attr is None and val is None and default_attr is not None:
        if default_attr not in vec.fields:
            raise ScenarioError(f"the polygons carry no {default_attr!r} attribute: give {key} as "
                                f"{{ file = ..., field = \"<attribute>\" }} or {{ file = ..., value = <number> }}",
                                field=key)
        attr = default_attr
    if attr is None and val is None:
        val = 1.0
    vals = values_of(vec, key, attr, val, f"{key}.field" if attr is not None else f"{key}.value", positive)
    return rasterize(vec, ter, vals)


MAX_ZONE_ID = 2**31 - 1


def zone_id_grid(path: Path, ter: Terrain, key: str) -> np.ndarray:
    """A raster of zone ids (``report.zones``) on the DTM grid, south-up, as int64: resampled
    nearest (an id is a label, never averaged), nodata and cells outside the raster -> 0 (outside
    every zone). Refused, naming ``key``: a vector file, ids that are not whole numbers >= 0, and
    a raster with no zone (id > 0) on the DTM's valid cells."""
    if is_vector(path):
        raise InputRasterError("a raster of zone ids is needed (whole numbers, 0 or nodata = outside every zone), "
                               "not a vector file", field=key)
    g = read_to_grid(path, ter, key, resampling="nearest")
    frac = np.abs(g - np.round(g))
    if (frac > 1e-6).any():
        iy, ix = np.unravel_index(int(np.argmax(frac)), g.shape)
        raise InputRasterError(f"zone ids must be whole numbers (found {g[iy, ix]:g}): a raster of zone ids, "
                               "not of depths or fractions", field=key)
    if (g < 0).any() or (g > MAX_ZONE_ID).any():
        bad = float(g.min()) if (g < 0).any() else float(g.max())
        raise InputRasterError(f"zone ids must be in [0, {MAX_ZONE_ID}] (found {bad:g}); 0 or nodata is "
                               "outside every zone", field=key)
    ids = np.round(g).astype(np.int64)
    valid = ids > 0
    if ter.nodata_mask is not None:
        valid &= ~ter.nodata_mask
    if not valid.any():
        raise InputRasterError("the zones raster does not overlap the DTM (no DTM cell with a zone id > 0)",
                               field=key)
    return ids


def wall_segments(path: Path, value, ter: Terrain, warnings: list[str]) -> list[tuple]:
    _, layer, _, _, crs = source_of(value)
    vec = read_vector(path, ter, "zones.walls", LINES, layer, crs, key="zones.walls")
    warnings.extend(vec.warnings)
    return segments(vec)


def read_line(path: Path, value, ter: Terrain, key: str, warnings: list[str]) -> np.ndarray:
    """The one reader of a path line (``report.path``, ``observed.thalweg``): the (n, 2) vertices,
    in the DTM's CRS, of the single line of the file at ``path`` (``value``: the scenario's path
    or ``{file, layer, crs}``); refused where it lies outside the DTM."""
    _, layer, _, _, crs = source_of(value)
    vec = read_vector(path, ter, key, LINES, layer, crs, key=key)
    warnings.extend(vec.warnings)
    line = polyline(vec, key)
    x0, x1, y0, y1 = ter.extent()
    if line[:, 0].max() < x0 or line[:, 0].min() > x1 or line[:, 1].max() < y0 or line[:, 1].min() > y1:
        what = "thalweg" if key.endswith("thalweg") else "path"
        raise InputRasterError(f"the {what} lies outside the DTM", field=key)
    return line


def _observed_polygon(path: Path, obs, ter: Terrain, warnings: list[str]) -> np.ndarray:
    vec = read_vector(path, ter, "observed.polygon", POLYGONS, obs.layer, obs.crs, key="observed")
    warnings.extend(vec.warnings)
    return rasterize(vec, ter, [1.0] * len(vec.geoms)) > 0


def observed_on_grid(obs, ter: Terrain, path_of, sim_threshold: float, warnings: list[str],
                     path_line: tuple[np.ndarray, float] | None = None):
    """``[observed]`` on the terrain grid as an ``engine.scores.Observation``; refused where it
    does not intersect the DTM. ``path_of`` resolves a scenario path (or is the scene's
    ``InputReader``, which reads each file once). ``path_line``: (vertices,
    full corridor width) of ``report.path``, the thalweg where ``observed.thalweg`` is not given."""
    from engine.scores import Observation

    reader = path_of if isinstance(path_of, InputReader) else InputReader(path_of, warnings)
    depth = obs_thr = None
    thr = obs.simulated_threshold if obs.simulated_threshold is not None else sim_threshold
    if obs.polygon is not None:
        p = reader.resolve(obs.polygon)
        foot = reader._once("vector", "observed.polygon", p, lambda: _observed_polygon(p, obs, ter, warnings))
        key, source = "observed.polygon", obs.polygon
    else:
        p = reader.resolve(obs.depth)
        depth = reader._once("raster", "observed.depth", p, lambda: read_to_grid(
            p, ter, "observed.depth", resampling="nearest", crs=obs.crs, crs_key="observed.crs"))
        key, source = "observed.depth", obs.depth
        # the same threshold as the simulated footprint unless given: a run scored against its
        # own depth raster is then a perfect match
        obs_thr = obs.threshold if obs.threshold is not None else thr
        foot = depth > obs_thr
    if ter.nodata_mask is not None:
        foot = foot & ~ter.nodata_mask
    if not foot.any():
        raise InputRasterError("the observed area does not intersect the DTM (no DTM cell inside it)", field=key)
    line, width = None, obs.corridor_width
    if obs.thalweg is not None:
        line = reader.line(obs.thalweg, ter, "observed.thalweg")
    elif path_line is not None:
        line, width = path_line
    which = obs.footprint or ("deposit_depth" if obs.polygon is not None else "max_depth")
    return Observation(foot, depth, line, width, which, thr, f"{key} = {source}", obs_thr,
                       "observed.threshold" if obs.threshold is not None else
                       "the simulated threshold (observed.threshold not given)")


def read_output_grid(path: Path, field: str) -> tuple[np.ndarray, Terrain]:
    """A run's product raster (``max_depth.tif``, ...) south-up, NaN for nodata, and a flat
    ``Terrain`` of its grid and CRS (to score an existing run)."""
    from engine.crs import load_rasterio

    load_rasterio()
    import rasterio
    from rasterio.errors import RasterioIOError

    p = Path(path)
    if not p.is_file():
        raise InputRasterError(f"file not found: {p} (not a run's output folder?)", field=field)
    try:
        with rasterio.open(p) as ds:
            a = ds.read(1, masked=True).astype(np.float64).filled(np.nan)
            tr, crs = ds.transform, ds.crs
    except RasterioIOError as e:
        raise InputRasterError(f"not a readable raster ({_short(e)})", field=field) from None
    if tr.b != 0 or tr.d != 0 or tr.a <= 0 or tr.e >= 0:
        raise InputRasterError("not a north-up grid as a run writes it", field=field)
    ny, nx = a.shape
    ter = Terrain(np.zeros((ny, nx)), tr.c + 0.5 * tr.a, tr.f + tr.e * (ny - 0.5), tr.a, -tr.e,
                  crs.to_string() if crs else None)
    return a[::-1].copy(), ter


# --------------------------------------------------------------------------- the scene's reader
class InputReader:
    """The one reader of a scenario's input files (``engine.scene.build_scene`` asks it for each
    input once): one method per kind of input (the DTM, the release, a zone, walls, a path line,
    the observed event), each reading its file through ``engine.io`` (rasters) or this module
    (vectors) once, keyed by (scenario key, resolved path). ``base``: the scenario's folder, which
    relative paths start from (or a function that resolves a scenario path); what the readers
    warn goes to ``warnings``; ``reads`` lists (kind, key, path) in the order they were read.
    Nothing here calls back into the scene: the input layer is only called."""

    def __init__(self, base, warnings: list[str]):
        self._resolve = base if callable(base) else None
        self.base = None if callable(base) or base is None else Path(base)
        self.warnings = warnings
        self.reads: list[tuple[str, str, str]] = []
        self._done: dict[tuple[str, str], object] = {}

    def resolve(self, value: str) -> Path:
        if self._resolve is not None:
            return Path(self._resolve(value))
        q = Path(value)
        return q if q.is_absolute() or self.base is None else self.base / q

    def _once(self, kind: str, key: str, path: Path, read):
        k = (key, str(path))
        if k not in self._done:
            self.reads.append((kind, key, str(path)))
            self._done[k] = read()
        return self._done[k]

    def dtm(self, value: str, crs: str | None) -> Terrain:
        from engine.io import read_dtm

        p = self.resolve(value)
        return self._once("raster", "terrain.dtm", p, lambda: read_dtm(p, crs=crs))

    def release(self, rel, ter: Terrain) -> tuple[np.ndarray, dict, str]:
        """(thickness grid, what the DTM leaves out, key) of ``release.raster`` or ``release.polygon``."""
        from engine.io import read_release_raster

        if rel.raster is not None:
            p = self.resolve(rel.raster)
            g, clip = self._once("raster", "release.raster", p, lambda: read_release_raster(
                p, ter, "release.raster", crs=rel.crs, crs_key="release.crs"))
            return g, clip, "release.raster"
        p = self.resolve(rel.polygon)
        g, clip = self._once("vector", "release.polygon", p, lambda: release_grid(p, ter, rel, self.warnings))
        return g, clip, "release.polygon"

    def zone(self, value, ter: Terrain, key: str, default_attr: str | None, positive: bool) -> np.ndarray:
        """A zone of a vector file (``value``: its path or ``{file, ...}``) or of a raster (a path)."""
        if not isinstance(value, str) or is_vector(value):
            p = self.resolve(source_of(value)[0])
            return self._once("vector", key, p, lambda: zone_grid(p, value, ter, key, default_attr, positive,
                                                                   self.warnings))
        p = self.resolve(value)
        return self._once("raster", key, p, lambda: read_to_grid(p, ter, key, resampling="nearest"))

    def zone_ids(self, value: str, ter: Terrain, key: str = "report.zones") -> np.ndarray:
        """The zone-id raster of ``report.zones`` on the DTM grid (``zone_id_grid``)."""
        p = self.resolve(value)
        return self._once("raster", key, p, lambda: zone_id_grid(p, ter, key))

    def walls(self, value, ter: Terrain) -> list[tuple]:
        p = self.resolve(source_of(value)[0])
        return self._once("vector", "zones.walls", p, lambda: wall_segments(p, value, ter, self.warnings))

    def line(self, value, ter: Terrain, key: str) -> np.ndarray:
        p = self.resolve(source_of(value)[0])
        return self._once("vector", key, p, lambda: read_line(p, value, ter, key, self.warnings))

    def observed(self, obs, ter: Terrain, sim_threshold: float, path_line=None):
        return observed_on_grid(obs, ter, self, sim_threshold, self.warnings, path_line)
