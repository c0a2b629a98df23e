"""Rasters (any format GDAL reads) / NetCDF / PNG in and out (rasterio/xarray; vectors: engine/gis.py).

The input layer points one way: ``engine.crs`` <- this module <- ``engine.gis``; nothing here
imports ``engine.gis``.

Rasters are handed to the numerics south-up (row 0 = smallest y); files are north-up.
Output GeoTIFFs are Cloud Optimized (COG driver: tiled, DEFLATE-compressed, overviews)
on the DTM's CRS and grid with a nodata value.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from engine.crs import crs_of_raster, load_rasterio, user_crs
from engine.errors import InputRasterError
from engine.terrain import Terrain

NODATA = -9999.0
# file suffix -> the only GDAL drivers that open it (an ESRI ASCII grid is never a guess);
# other suffixes are identified by GDAL
RASTER_DRIVERS = {".asc": "AAIGrid"}



def _open(path: Path, field: str):
    load_rasterio()
    import rasterio
    from rasterio.errors import RasterioIOError

    text = str(path)
    if text.startswith("/vsi") or "://" in text:  # only plain files: no GDAL virtual file system
        raise InputRasterError("not a plain file path", field=field)
    if not Path(path).is_file():
        raise InputRasterError(f"file not found: {path}", field=field)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return rasterio.open(path, driver=RASTER_DRIVERS.get(Path(path).suffix.lower()))
    except RasterioIOError as e:
        raise InputRasterError(f"not a readable raster ({e})", field=field) from None


def raster_header(path: Path, field: str) -> dict:
    """Size, bands, data types and block shape of a raster from its header alone (no pixel is
    read), so that limits are checked before any read allocates (``service/submit.py``)."""
    with _open(path, field) as ds:
        blocks = ds.block_shapes or [(ds.height, ds.width)]
        return {"width": int(ds.width), "height": int(ds.height), "cells": int(ds.width) * int(ds.height),
                "count": int(ds.count), "dtypes": list(ds.dtypes),
                "block_cells": max(int(rows) * int(cols) for rows, cols in blocks)}


def read_dtm(path: Path, field: str = "terrain.dtm", crs: str | None = None) -> Terrain:
    """A DTM raster (any format GDAL reads) as a ``Terrain``; requires a projected CRS, its own
    or ``crs`` (``terrain.crs``) assigned where it has none, and a north-up grid."""
    with _open(path, field) as ds:
        ds_crs = crs_of_raster(ds.crs, crs, field, "terrain.crs")
        if ds_crs is None:
            raise InputRasterError("the DTM has no CRS; a projected CRS is required (an ESRI ASCII grid "
                                   "takes it from its .prj; or give terrain.crs)", field=field)
        if not ds_crs.is_projected:
            raise InputRasterError(f"the DTM's CRS ({ds_crs}) is not projected; reproject it to metres", field=field)
        tr = ds.transform
        if tr.b != 0 or tr.d != 0:
            raise InputRasterError("rotated rasters are not supported", field=field)
        if ds.width < 2 or ds.height < 1:
            raise InputRasterError("the DTM needs at least 2 columns", field=field)
        try:
            z = ds.read(1, masked=True).astype(np.float64)
        except Exception as e:  # noqa: BLE001 - GDAL read errors of corrupt files
            raise InputRasterError(f"cannot read the DTM's pixels ({e})", field=field) from None
        crs = ds_crs.to_string()
    dx = abs(tr.a)
    dy = abs(tr.e)
    mask = np.ma.getmaskarray(z) | ~np.isfinite(z.filled(np.nan))
    zz = z.filled(np.nan)
    if mask.all():
        raise InputRasterError("the DTM has no valid cells", field=field)
    if mask.any():
        zz = _fill_nearest(zz, mask)
    if tr.e < 0:  # north-up file -> south-up array
        zz = zz[::-1].copy()
        mask = mask[::-1].copy()
        y0 = tr.f + tr.e * (z.shape[0] - 0.5)
    else:
        y0 = tr.f + tr.e * 0.5
    x0 = tr.c + tr.a * 0.5 if tr.a > 0 else tr.c + tr.a * (z.shape[1] - 0.5)
    if tr.a < 0:
        zz = zz[:, ::-1].copy()
        mask = mask[:, ::-1].copy()
    ter = Terrain(zz, x0, y0, dx, dy, crs)
    ter.nodata_mask = mask
    return ter


def _fill_nearest(z, mask):
    from scipy import ndimage

    idx = ndimage.distance_transform_edt(mask, return_distances=False, return_indices=True)
    return z[tuple(idx)]


def transform_of(ter: Terrain):
    from affine import Affine

    ny, nx = ter.z.shape
    top = ter.y0 + (ny - 0.5) * ter.dy
    return Affine(ter.dx, 0.0, ter.x0 - 0.5 * ter.dx, 0.0, -ter.dy, top)


def read_to_grid(path: Path, ter: Terrain, field: str, resampling: str = "bilinear",
                 crs: str | None = None, crs_key: str | None = None) -> np.ndarray:
    """A raster (any format GDAL reads, any CRS and grid) reprojected onto the terrain grid,
    south-up; nodata -> 0. ``crs`` (the scenario's ``crs_key``) is assigned where it has none."""
    return _to_grid(*_read_source(path, field, crs, crs_key), ter, field, resampling)


def read_release_raster(path: Path, ter: Terrain, field: str, crs: str | None = None,
                        crs_key: str | None = None) -> tuple[np.ndarray, dict]:
    """A thickness raster on the terrain grid (``read_to_grid``, bilinear) and what of it the
    DTM's extent leaves out, measured on the file's own grid: ``{"volume": sum of thickness x
    cell area of the file, "lost_volume", "lost_area", "lost_bbox": (x0, y0, x1, y1) in the DTM's
    CRS or None}`` (thickness x plan area, m3; cells whose centre is outside the DTM, the box to
    their edges)."""
    src_f, src_tr, src_crs = _read_source(path, field, crs, crs_key)
    grid = _to_grid(src_f, src_tr, src_crs, ter, field, "bilinear")
    pos = np.isfinite(src_f) & (src_f > 0)
    iy, ix = np.nonzero(pos)
    cell = abs(src_tr.a * src_tr.e - src_tr.b * src_tr.d)
    xs, ys = src_tr @ (ix + 0.5, iy + 0.5)
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    dst_crs = user_crs(ter.crs, "terrain.crs")
    if src_crs != dst_crs and xs.size:
        from rasterio.warp import transform

        xs, ys = (np.asarray(v, float) for v in transform(src_crs, dst_crs, xs, ys))
    x0, x1, y0, y1 = ter.extent()
    out = ~((xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)) if ter.z.shape[0] > 1 else ~((xs >= x0) & (xs <= x1))
    vals = src_f[iy, ix]
    hx, hy = 0.5 * abs(src_tr.a), 0.5 * abs(src_tr.e)  # the cells' edges (about, where reprojected)
    info = {"volume": float(vals.sum() * cell), "lost_volume": float(vals[out].sum() * cell),
            "lost_area": float(out.sum() * cell),
            "lost_bbox": (float(xs[out].min() - hx), float(ys[out].min() - hy), float(xs[out].max() + hx),
                          float(ys[out].max() + hy)) if out.any() else None}
    return grid, info


def _read_source(path: Path, field: str, crs: str | None, crs_key: str | None):
    """(band 1 north-up as float64 with nodata as NaN, transform, CRS) of an input raster."""
    with _open(path, field) as ds:
        src_crs = crs_of_raster(ds.crs, crs, field, crs_key or field.rsplit(".", 1)[0] + ".crs")
        if src_crs is None:
            hint = f"; give {crs_key}" if crs_key else ""
            raise InputRasterError(f"the raster has no CRS{hint}", field=field)
        try:
            src = ds.read(1, masked=True).astype(np.float64)
        except Exception as e:  # noqa: BLE001
            raise InputRasterError(f"cannot read the raster's pixels ({e})", field=field) from None
        src_tr = ds.transform
    src_f = src.filled(np.nan)
    if np.isinf(src_f).any():
        raise InputRasterError("the raster holds infinite values", field=field)
    return src_f, src_tr, src_crs


def _to_grid(src_f: np.ndarray, src_tr, src_crs, ter: Terrain, field: str, resampling: str) -> np.ndarray:
    load_rasterio()
    from rasterio.warp import Resampling, reproject

    ny, nx = ter.z.shape
    dst = np.full((ny, nx), np.nan)
    reproject(src_f, dst, src_transform=src_tr, src_crs=src_crs, dst_transform=transform_of(ter),
              dst_crs=user_crs(ter.crs, "terrain.crs"), resampling=getattr(Resampling, resampling),
              src_nodata=np.nan, dst_nodata=np.nan)
    dst = np.nan_to_num(dst, nan=0.0)
    return dst[::-1].copy()


def write_geotiff(path: Path, grid: np.ndarray, ter: Terrain, nodata: float = NODATA,
                  description: str = "", colormap: dict | None = None, units: str = "") -> None:
    """A COG of ``grid`` (south-up, NaN = nodata) on the terrain's CRS and grid."""
    crs = user_crs(ter.crs, "terrain.crs") if ter.crs else None
    write_cog(path, grid[::-1], crs, transform_of(ter), nodata, description, colormap, units)


def write_cog(path: Path, north_up: np.ndarray, crs, transform, nodata: float = NODATA,
              description: str = "", colormap: dict[int, tuple[int, int, int, int]] | None = None,
              units: str = "") -> None:
    """The one raster writer of the project: a float32 Cloud Optimized GeoTIFF (DEFLATE, 256 px
    tiles, averaged overviews) of a north-up array (NaN = nodata) with its CRS and transform, and
    the band's description and units where given.
    With ``colormap`` (class -> RGBA) a class raster instead: uint8 with that colour table,
    nodata 255, nearest-neighbour overviews (an average of classes is no class)."""
    load_rasterio()
    from rasterio.io import MemoryFile
    from rasterio.shutil import copy as rio_copy

    dtype = "uint8" if colormap is not None else "float32"
    if colormap is not None:
        nodata = 255
    arr = np.where(np.isfinite(north_up), north_up, nodata).astype(dtype)
    ny, nx = arr.shape
    profile = dict(driver="GTiff", width=nx, height=ny, count=1, dtype=dtype, crs=crs, transform=transform,
                   nodata=nodata)
    with MemoryFile() as mem:
        with mem.open(**profile) as ds:
            ds.write(arr, 1)
            if description:
                ds.set_band_description(1, description)
            if units:
                ds.set_band_unit(1, units)
            if colormap is not None:
                ds.write_colormap(1, colormap)
        with mem.open() as src:
            rio_copy(src, str(path), driver="COG", compress="DEFLATE", blocksize=256,
                     overview_resampling="nearest" if colormap is not None else "average")


def read_band(path: Path, field: str = "raster") -> tuple[np.ndarray, object, object]:
    """(band 1 north-up as float64 with nodata as NaN, CRS, transform) of a raster the project
    wrote (an ensemble's member products)."""
    with _open(path, field) as src:
        return src.read(1, masked=True).astype(np.float64).filled(np.nan), src.crs, src.transform


GRID_VARS = {
    "depth": ("flow depth normal to the bed", "m"),
    "speed": ("depth-averaged speed", "m s-1"),
    "basal_excess_pore_pressure": ("basal excess pore pressure", "Pa"),
    "p_rel": ("relative basal excess pore pressure", "1"),
    "solid_depth": ("solid phase depth normal to the bed", "m"),
    "fluid_depth": ("fluid phase depth normal to the bed", "m"),
    "porosity": ("porosity h_w / h", "1"),
}

# 1D node profiles: file variable <- (key of the recorder's profile, attributes)
NODE_VARS = {
    "node_x": ("x", {"units": "m", "long_name": "node position"}),
    "node_depth": ("hn", {"units": "m", "long_name": "node depth normal to the bed"}),
    "node_speed": ("speed", {"units": "m s-1", "long_name": "node speed"}),
    "node_basal_excess_pore_pressure": ("pb", {"units": "Pa", "long_name": "node basal excess pore pressure"}),
}


class SnapshotWriter:
    """``snapshots.nc`` written frame by frame: CF-1.8 NetCDF-4 (HDF5) through h5netcdf.

    The file is created by the constructor (at the start of the run); ``start`` writes the grid
    (x, y cell centres, CRS); each ``frame`` extends the unlimited ``time`` dimension by one and
    writes that frame's grids ``(time, y, x)`` as float32 and, in 1D, the node profiles
    ``(time, node)`` and the FD columns ``(time, node, zeta)`` (float64, as the solver holds them;
    NaN pads a frame with fewer nodes, -1 the phase). The grids are chunked one frame by
    ``CHUNK`` x ``CHUNK`` cells and only the chunks that hold flow are written: those the frame's
    ``tiles`` (the gridder's written tiles, see ``engine.outputs.FrameSink``) touch and that hold a
    value other than the variable's fill. An unwritten chunk reads as the fill (0; NaN for
    ``porosity``, whose dry cells are NaN) and costs neither time nor bytes, so a frame's cost
    follows the flow, not the DTM. The node variables are chunked one frame per chunk. Every
    variable along ``time`` is shuffled and gzip-compressed at ``level`` (1: fast), so nothing
    accumulates in memory and a reader takes one frame without inflating the others. HDF5
    writes one dataset at a time (h5py has no multi-dataset write), so a frame is one write per
    variable and written chunk. ``close`` ends the file; a file with no frame gets the last grids
    of ``fallback`` (if given) at t = 0, as before.

    It is the frame sink of ``engine.outputs.Recorder``; use it as a context manager or call
    ``close``.
    """

    CHUNK = 128  # cells: the side of a grid chunk
    GROW = 64  # frames: the time dimension is extended by this many at once
    NAN_FILL = ("porosity",)  # grids whose empty cells are NaN, not 0

    def __init__(self, path: Path | str, level: int = 1):
        import h5netcdf

        self.path = Path(path)
        self.level = level
        self.n = 0
        self.dim = None
        self._vars: list[str] = []
        self._h5: dict = {}  # the variables' HDF5 datasets, written directly (h5netcdf's per-write checks cost more)
        self._nodes = 0
        self._grid_mapping: dict = {}
        self._fill: dict[str, float] = {}  # the grids' fill values
        self._room = 0  # frames the time dimension holds (>= n; cut to n at close)
        self._f = h5netcdf.File(self.path, "w")

    # ------------------------------------------------------------------ the sink protocol
    def start(self, ter: Terrain, dim: int) -> None:
        f = self._f
        xs, ys = ter.cell_centres()
        self.dim = dim
        self._shape = ter.z.shape
        f.attrs.update({"Conventions": "CF-1.8", "title": "runout snapshots", "crs": ter.crs or "",
                        "dimension": np.int64(dim)})
        f.dimensions["time"] = None
        f.dimensions["y"] = len(ys)
        f.dimensions["x"] = len(xs)
        tv = f.create_variable("time", ("time",), np.float64, chunks=(1024,), fillvalue=np.nan)
        tv.attrs.update({"units": "s", "long_name": "simulated time", "standard_name": "time"})
        self._h5["time"] = getattr(tv, "_h5ds", tv)
        for name, vals in (("x", xs), ("y", ys)):
            v = f.create_variable(name, (name,), np.float64, data=np.asarray(vals, np.float64), fillvalue=np.nan)
            v.attrs.update({"units": "m", "standard_name": f"projection_{name}_coordinate"})
        self._grid_mapping = self._spatial_ref(ter.crs)

    def _spatial_ref(self, crs: str | None) -> dict:
        """The CF grid-mapping variable ``spatial_ref`` (its ``crs_wkt``, and GDAL's ``spatial_ref``)
        that every grid names in ``grid_mapping``, so that GDAL and QGIS read the DTM's CRS."""
        if not crs:
            return {}
        load_rasterio()
        from rasterio.crs import CRS

        wkt = CRS.from_user_input(crs).to_wkt()
        v = self._f.create_variable("spatial_ref", (), np.int32, data=np.int32(0))
        v.attrs.update({"crs_wkt": wkt, "spatial_ref": wkt, "long_name": "coordinate reference system"})
        return {"grid_mapping": "spatial_ref"}

    def _var(self, name: str, dims: tuple, dtype, attrs: dict, fill=np.nan) -> None:
        f = self._f
        sizes = tuple(f.dimensions[d].size for d in dims[1:])
        if dims[1:] == ("y", "x"):
            chunks = (1,) + tuple(min(n, self.CHUNK) for n in sizes)
            # a grid's fill is 0 (no _FillValue attribute: a reader must not mask the dry cells), NaN for
            # the grids whose empty cells are NaN
            fv = dtype(np.nan) if name in self.NAN_FILL else None
            self._fill[name] = np.nan if name in self.NAN_FILL else 0.0
        else:
            chunks = (1,) + sizes
            fv = dtype(fill)
        v = f.create_variable(name, dims, dtype, chunks=chunks, fillvalue=fv, compression="gzip",
                              compression_opts=self.level, shuffle=True)
        v.attrs.update(attrs)
        self._vars.append(name)
        self._h5[name] = getattr(v, "_h5ds", v)

    def _chunks(self, tiles) -> list[tuple[slice, slice]]:
        """The (y, x) slices of the grid chunks the tiles touch (every chunk if ``tiles`` is None)."""
        ny, nx = self._shape
        c = self.CHUNK
        if tiles is None:
            cy, cx = np.meshgrid(np.arange((ny + c - 1) // c), np.arange((nx + c - 1) // c), indexing="ij")
            cy, cx = cy.ravel(), cx.ravel()
        else:
            size, ty, tx = tiles
            ty, tx = np.asarray(ty, np.int64), np.asarray(tx, np.int64)
            ncx = (nx + c - 1) // c
            k = np.unique(np.concatenate([(ty * size + dy) // c * ncx + (tx * size + dx) // c
                                          for dy in (0, size - 1) for dx in (0, size - 1)]))
            cy, cx = np.divmod(k, ncx)
        return [(slice(a * c, min((a + 1) * c, ny)), slice(b * c, min((b + 1) * c, nx))) for a, b in zip(cy, cx)]

    def _create(self, grids: dict, profile: dict | None) -> None:
        for k, (long, unit) in GRID_VARS.items():
            if k in grids:
                self._var(k, ("time", "y", "x"), np.float32, {"long_name": long, "units": unit,
                                                              **self._grid_mapping})
        for k in sorted(grids):
            if k.endswith("_depth") and k not in GRID_VARS:
                self._var(k, ("time", "y", "x"), np.float32, {"long_name": k.replace("_", " "), "units": "m",
                                                              **self._grid_mapping})
        if profile is None:
            return
        f = self._f
        self._nodes = len(profile["x"])
        f.dimensions["node"] = self._nodes
        for name, (_, attrs) in NODE_VARS.items():
            self._var(name, ("time", "node"), np.float64, dict(attrs))
        if profile.get("phase") is not None:
            self._var("node_phase", ("time", "node"), np.float64, {"long_name": "node phase (0 solid, 1 fluid)"})
        if profile.get("p_column") is not None:
            f.dimensions["zeta"] = np.shape(profile["p_column"])[1]
            self._var("node_pore_pressure_column", ("time", "node", "zeta"), np.float64,
                      {"units": "Pa", "long_name": "excess pore pressure on the FD column"})

    def _padded(self, a, fill: float) -> np.ndarray:
        a = np.asarray(a, np.float64)
        out = np.full((self._nodes,) + a.shape[1:], fill)
        n = min(len(a), self._nodes)
        out[:n] = a[:n]
        return out

    def frame(self, t: float, grids: dict, profile: dict | None = None, tiles=None) -> None:
        """One output time (the sink protocol, ``engine.outputs.FrameSink``); ``tiles``: (size,
        rows, columns) of the tiles outside which every grid holds its fill, None: anywhere."""
        if self.n == 0:
            self._create(grids, profile)
        i = self.n
        if i >= self._room:  # grown in blocks (h5netcdf's resize visits every variable), cut to size at close
            self._room = i + self.GROW
            self._f.resize_dimension("time", self._room)
        v = self._h5
        v["time"][i] = t
        chunks = None
        for k in self._vars:
            if k not in grids or k not in self._fill:
                continue
            if chunks is None:
                chunks = self._chunks(tiles)
            a = grids[k]
            nan = self._fill[k] != 0.0
            for sy, sx in chunks:
                block = np.asarray(a[sy, sx], np.float32)
                if (np.isnan(block).all() if nan else not block.any()):
                    continue  # all fill: left unwritten
                v[k][i, sy, sx] = block
        if profile is not None and self._nodes:
            for name, (key, _) in NODE_VARS.items():
                v[name][i] = self._padded(profile[key], np.nan)
            if "node_phase" in v and profile.get("phase") is not None:
                v["node_phase"][i] = self._padded(profile["phase"], -1.0)
            if "node_pore_pressure_column" in v and profile.get("p_column") is not None:
                v["node_pore_pressure_column"][i] = self._padded(profile["p_column"], np.nan)
        self.n += 1

    def close(self, fallback: dict | None = None) -> None:
        if self._f is None:
            return
        try:
            if self.n == 0 and fallback and self.dim is not None:
                self.frame(0.0, fallback)
            if self._room > self.n:
                self._f.resize_dimension("time", self.n)
        finally:
            self._f.close()
            self._f = None

    def __enter__(self) -> SnapshotWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_netcdf(path: Path, ter: Terrain, frames: list[dict], dim: int, profiles: list[dict] | None = None) -> None:
    """``snapshots.nc`` of frames held in memory (``{"t", **grids}``; 1D ``profiles`` as the
    recorder makes them), through the same writer as a streamed run."""
    with SnapshotWriter(path) as w:
        w.start(ter, dim)
        for i, fr in enumerate(frames):
            w.frame(fr["t"], {k: v for k, v in fr.items() if k != "t"}, profiles[i] if profiles else None)


def write_profile_png(path: Path, prof: dict, summ: dict, labels: dict, title: str) -> None:
    """``profile.png``: the peaks along report.path (``engine.scores.along_path``'s profile; each
    grid's max across the corridor solid, its mean over the reached cells dashed), one panel per
    grid, over the terrain profile with the release's top and the runout point marked."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = len(labels)
    fig = Figure(figsize=(9, 2.1 * (n + 1.4)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(n + 1, 1, sharex=True, gridspec_kw={"height_ratios": [1] * n + [1.4]})
    s = prof["s_m"]
    colours = ["tab:blue", "tab:red", "tab:purple", "tab:green"]
    for ax, (name, label), c in zip(axes[:-1], labels.items(), colours, strict=False):
        ax.plot(s, prof[f"{name}_max"], "-", color=c, lw=1.4, label="max across the corridor")
        ax.plot(s, prof[f"{name}_mean"], "--", color=c, lw=1.0, label="mean over the reached cells")
        ax.set_ylabel(label)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axt = axes[-1]
    axt.fill_between(s, np.nanmin(prof["z_m"]) - 0.02 * np.ptp(prof["z_m"]), prof["z_m"], color="0.85")
    axt.plot(s, prof["z_m"], "k-", lw=1.2, label="terrain along the path")
    st, en = summ.get("start"), summ.get("end")
    if st is not None:
        axt.plot([st["s_m"]], [st["z_m"]], "v", color="tab:orange", ms=8, label="release top (projected)")
    if en is not None:
        axt.plot([en["s_m"]], [en["z_m"]], "o", color="tab:red", ms=7, label=f"runout point, s = {en['s_m']:.0f} m")
        for ax in axes:
            ax.axvline(en["s_m"], color="tab:red", lw=0.8, alpha=0.6)
    if st is not None and en is not None:
        axt.plot([st["s_m"], en["s_m"]], [st["z_m"], en["z_m"]], ":", color="tab:orange", lw=1.0,
                 label=f"travel angle {summ.get('travel_angle_deg') or float('nan'):.1f} deg")
    axt.set_xlabel("distance along the path from its first vertex (m)")
    axt.set_ylabel("elevation (m)")
    axt.grid(alpha=0.3)
    axt.legend(fontsize=8, loc="upper right")
    axes[0].set_title(f"{title} (corridor half-width {summ['buffer_half_width_m']:g} m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
