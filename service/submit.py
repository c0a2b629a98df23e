"""Accepting a job: save the uploads, validate everything, hash, publish, queue.

Uploads are written into a staging folder of the store (``tmp/<host>-<pid>-<uuid>/inputs``); every
uploaded raster's header (size, bands, blocks) is checked against ``RUNOUT_MAX_CELLS`` before a
pixel is read; the scenario's input paths are set to them; the engine validates the scenario
(``load_scenario``), the frame count is checked against ``RUNOUT_MAX_FRAMES``, the rasters are
read (``api.inspect`` in the input sandbox, ``service/sandbox.py``: a child process under memory and
CPU limits, which refuses a vector file over ``RUNOUT_MAX_FEATURES`` or ``RUNOUT_MAX_VECTOR_VERTICES``
from its header and a particle count over ``RUNOUT_MAX_PARTICLES`` before making the particles); then the folder is renamed to ``jobs/<id>`` in one step (the job is ``accepted``
in the store) and the task is queued by name. A refused job leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from engine.errors import InputRasterError, RunoutError
from service.errors import (
    ApiError,
    LimitExceeded,
    PayloadTooLarge,
    Unavailable,
    Unprocessable,
    from_domain,
)
from worker import jobs
from worker.jobs import ACCEPTED, RUNNING, TERMINAL
from worker.settings import Settings
from worker.store import (
    JobStore,
    new_job_record,
    remove_tree,
    run_id_of,
    scoped_id,
    write_json_atomic,
)

if TYPE_CHECKING:
    from worker.dispatch import Dispatcher

log = logging.getLogger("runout.api")

# multipart part -> (file name in inputs/, scenario path)
PARTS = {
    "dtm": ("dtm.tif", ("terrain", "dtm")),
    "release": ("release.tif", ("release", "raster")),
    "permeable": ("permeable.tif", ("zones", "permeable")),
    "erodible": ("erodible.tif", ("zones", "erodible_depth")),
    "observed": ("observed.tif", ("observed", "depth")),
    "thalweg": ("thalweg.geojson", ("observed", "thalweg")),
    "path": ("path.geojson", ("report", "path")),
    "zones": ("zones.tif", ("report", "zones")),
}
# engine field -> multipart part, for errors about an input file
FIELD_TO_PART = {"terrain.dtm": "dtm", "release.raster": "release", "release.polygon": "release",
                 "release": "release", "zones.permeable": "permeable", "zones.erodible_depth": "erodible",
                 "observed.polygon": "observed", "observed.depth": "observed", "observed.thalweg": "thalweg",
                 "report.path": "path", "report.zones": "zones"}

TIFF_MAGIC = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
# the keys an ESRI ASCII grid's header starts with (GDAL's AAIGrid driver opens it, by name)
ASCII_GRID_KEYS = (b"ncols", b"nrows", b"xllcorner", b"xllcenter", b"yllcorner", b"yllcenter", b"cellsize")
HEAD_BYTES = 16
MAX_PRJ_BYTES = 64 * 1024


@dataclass
class Upload:
    part: str
    filename: str | None
    file: IO[bytes]


# vector uploads: file kind -> suffix the engine reads it by (engine/gis.py)
VECTOR_KINDS = {"json": "geojson", "zip": "zip", "gpkg": "gpkg", "fgb": "fgb"}
VECTOR_PARTS = {"release", "permeable", "erodible", "observed", "thalweg", "path"}
RASTER_PARTS = {"dtm", "release", "permeable", "erodible", "observed", "zones"}
# an ESRI ASCII grid's .prj as its own part: "<part>_prj"
PRJ_PARTS = {f"{p}_prj" for p in RASTER_PARTS}


def _kind(head: bytes) -> str:
    if head[:4] in TIFF_MAGIC:
        return "tiff"
    if head.lstrip()[:9].lower().startswith(ASCII_GRID_KEYS):
        return "asc"
    if head.lstrip()[:1] == b"{":
        return "json"
    if head[:4] == b"PK\x03\x04":  # a zipped Shapefile (or GeoPackage, GeoJSON)
        return "zip"
    if head[:8] == b"SQLite f":  # GeoPackage
        return "gpkg"
    if head[:3] == b"fgb":  # FlatGeobuf
        return "fgb"
    return "other"


def _set_input(raw: dict, sec: str, key: str, path: str) -> None:
    """Point the scenario key at the saved upload; a ``{layer, field, ...}`` table given for it
    (zones from a vector file) gets the path as its ``file``."""
    if not isinstance(raw.get(sec, {}), dict):
        raise Unprocessable("must be a table", field=sec)
    cur = raw.setdefault(sec, {}).get(key)
    if isinstance(cur, dict):
        cur["file"] = path
    else:
        raw[sec][key] = path


def _save(up: Upload, dest: Path, limit_bytes: int) -> dict:
    h = hashlib.sha256()
    size = 0
    with open(dest, "wb") as out:
        while chunk := up.file.read(1 << 20):
            size += len(chunk)
            if size > limit_bytes:
                raise PayloadTooLarge(f"upload exceeds the limit RUNOUT_MAX_UPLOAD_MB = {limit_bytes / 2**20:g} MB",
                                      field=up.part)
            h.update(chunk)
            out.write(chunk)
    if size == 0:
        raise Unprocessable("empty file", field=up.part, type_="input_raster_error")
    return {"file": f"inputs/{dest.name}", "sha256": h.hexdigest(), "bytes": size, "filename": up.filename}


MAX_JSON_DEPTH = 32


def json_depth(data: Any, limit: int = MAX_JSON_DEPTH) -> int:
    """Nesting depth of parsed JSON, walked without recursion; stops counting past ``limit``."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        obj, d = stack.pop()
        if isinstance(obj, (dict, list)):
            deepest = max(deepest, d)
            if deepest > limit:
                return deepest
            stack.extend((v, d + 1) for v in (obj.values() if isinstance(obj, dict) else obj))
    return deepest


def parse_scenario(text: str) -> tuple[dict, dict[str, str]]:
    """The scenario part: JSON (the schema without file paths), or the TOML file the CLI runs.
    Returns the scenario and, for TOML, its file keys (``"terrain.dtm"`` -> the file name they
    give), taken out of the scenario to be matched to the uploads by name (``match_files``)."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        if text.lstrip()[:1] == "{":
            raise Unprocessable(f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}",
                                field="scenario") from None
        return _parse_toml(text)
    except RecursionError:
        raise Unprocessable(f"JSON nested deeper than {MAX_JSON_DEPTH} levels", field="scenario") from None
    if json_depth(data) > MAX_JSON_DEPTH:
        raise Unprocessable(f"JSON nested deeper than {MAX_JSON_DEPTH} levels", field="scenario")
    if not isinstance(data, dict):
        raise Unprocessable("must be a JSON object (the scenario schema without file paths)", field="scenario")
    from engine.config import INPUT_PATH_KEYS  # not at import: the API starts without numpy

    for sec, key in INPUT_PATH_KEYS:
        v = data[sec].get(key) if isinstance(data.get(sec), dict) else None
        if isinstance(v, str) or (isinstance(v, dict) and "file" in v):
            raise Unprocessable("file paths are set from the uploaded parts; leave this key out",
                                field=f"{sec}.{key}" + (".file" if isinstance(v, dict) else ""))
    return data, {}


def _parse_toml(text: str) -> tuple[dict, dict[str, str]]:
    import tomllib

    from engine.config import INPUT_PATH_KEYS

    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as e:
        raise Unprocessable(f"neither a JSON object nor valid TOML: {str(e)[:200]}", field="scenario") from None
    if json_depth(data) > MAX_JSON_DEPTH:
        raise Unprocessable(f"TOML nested deeper than {MAX_JSON_DEPTH} levels", field="scenario")
    files: dict[str, str] = {}
    for sec, key in INPUT_PATH_KEYS:
        table = data.get(sec)
        v = table.get(key) if isinstance(table, dict) else None
        if isinstance(v, str) and isinstance(table, dict):
            files[f"{sec}.{key}"] = v
            del table[key]
        elif isinstance(v, dict) and isinstance(v.get("file"), str):
            files[f"{sec}.{key}"] = v.pop("file")
    return data, files


def _stem(name: str) -> tuple[str, str]:
    base = name.replace("\\", "/").rsplit("/", 1)[-1]
    stem, dot, ext = base.rpartition(".")
    return (stem, ext.lower()) if dot else (base, "")


def match_files(files: dict[str, str], uploads: list[Upload]) -> None:
    """Each file key of a TOML scenario names one of the uploads, by its file name (a ``.shp``
    or ``.asc`` may come zipped under the same stem), uploaded as the part that sets that key."""
    for field, value in files.items():
        stem, ext = _stem(value)
        hits = [up for up in uploads if up.filename and (
            _stem(up.filename) == (stem, ext) or (_stem(up.filename) == (stem, "zip") and ext != "zip"))]
        part = FIELD_TO_PART.get(field)
        if part is None:
            raise Unprocessable(f"names the file {_stem(value)[0]}.{ext}, but the service takes no upload for this "
                                f"key (parts: {', '.join(PARTS)}); leave it out", field=field)
        if not hits:
            raise Unprocessable(f"names the file {stem}.{ext}: upload it as the part '{part}' (its file name "
                                f"{stem}.{ext}" + ("" if ext == "zip" else f" or {stem}.zip") + ")", field=field)
        if all(up.part != part for up in hits):
            raise Unprocessable(f"names the file {stem}.{ext}, uploaded as the part '{hits[0].part}'; this key is "
                                f"set by the part '{part}'", field=field)


def unzip_ascii_grid(zip_path: Path, asc: Path, prj: Path, limit_bytes: int, field: str) -> bool:
    """A zip holding one ESRI ASCII grid: its ``.asc`` (and the ``.prj`` of the same stem) written to
    ``asc`` (and ``prj``), True; a zip without a ``.asc`` (a zipped Shapefile): False. Run in the
    input sandbox; only those two members are read, each up to ``limit_bytes``."""
    import zipfile

    from engine.errors import InputTooLarge

    try:
        zf = zipfile.ZipFile(zip_path)
    except (zipfile.BadZipFile, OSError) as e:
        raise InputRasterError(f"not a readable zip ({type(e).__name__})", field=field) from None
    with zf:
        members = [i for i in zf.infolist() if not i.is_dir() and not i.filename.startswith("__MACOSX/")]
        grids = [i for i in members if i.filename.lower().endswith(".asc")]
        if not grids:
            return False
        if len(grids) > 1:
            raise InputRasterError(f"the zip holds {len(grids)} ESRI ASCII grids (.asc); give one", field=field)
        want = grids[0].filename[:-4].lower() + ".prj"
        prjs = [i for i in members if i.filename.lower() == want]
        for info, dest in [(grids[0], asc)] + [(i, prj) for i in prjs[:1]]:
            size = 0
            with zf.open(info) as src, open(dest, "wb") as out:
                while chunk := src.read(1 << 20):
                    size += len(chunk)
                    if size > limit_bytes:
                        raise InputTooLarge(f"{info.filename[-60:]} unzips to more than RUNOUT_MAX_UPLOAD_MB = "
                                            f"{limit_bytes / 2**20:g} MB", field=field)
                    out.write(chunk)
    return True


def geojson_thickness(path: Path, need: bool) -> float | None:
    """A GeoJSON release upload checked (its type; with ``need``, a numeric ``thickness`` on
    every feature): the thickness that every feature shares, else None. Run in the input
    sandbox (the text is parsed whole); its errors are domain errors naming the field."""
    from engine.errors import ScenarioError

    try:
        gj = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        where = f" at line {e.lineno} column {e.colno}" if isinstance(e, json.JSONDecodeError) else ""
        raise InputRasterError(f"not valid GeoJSON ({type(e).__name__}{where})", field="release") from None
    if not isinstance(gj, dict) or gj.get("type") not in ("FeatureCollection", "Feature", "Polygon", "MultiPolygon"):
        raise InputRasterError("GeoJSON must be a FeatureCollection, Feature, Polygon or MultiPolygon", field="release")
    if not need:
        return None
    feats = gj.get("features", [gj] if gj.get("type") == "Feature" else [])
    th = [((f or {}).get("properties") or {}).get("thickness") if isinstance(f, dict) else None
          for f in feats] if isinstance(feats, list) else []
    if not th or any(isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0
                     for t in th):
        raise ScenarioError("give release.thickness in the scenario or a numeric 'thickness' property on every feature",
                            field="release.thickness")
    values = {float(t) for t in th if isinstance(t, (int, float))}  # all of them, checked above
    return values.pop() if len(values) == 1 else None


def _release_geojson(settings: Settings, path: Path, scenario: dict) -> None:
    from service import sandbox

    rel = scenario.setdefault("release", {})
    need = rel.get("thickness") is None and rel.get("thickness_field") is None
    th = _engine(sandbox.run, settings, geojson_thickness, path, need)
    if th is not None:
        rel["thickness"] = th


def confine_inputs(scn: Any, stage: Path) -> None:
    """Every input file of the validated scenario is one of the uploads in ``stage/inputs``:
    no key may name another file of the server (an absolute path, ``..``, a link, ``/vsi...``)."""
    from engine.config import input_paths

    root = (stage / "inputs").resolve()
    for field, value in input_paths(scn):
        q = Path(value)
        target = (q if q.is_absolute() else stage / q).resolve()
        if value.startswith("/vsi") or target.parent != root or not target.is_file():
            raise Unprocessable("file paths are set from the uploaded parts; leave this key out", field=field)


def _engine(fn: Any, *args: Any) -> Any:
    """Call the engine; its domain errors become 4xx naming the field, anything else a 422 on the inputs."""
    try:
        return fn(*args)
    except RunoutError as e:
        err = from_domain(e)
        if e.field in FIELD_TO_PART and isinstance(e, InputRasterError):
            err.field = FIELD_TO_PART[e.field]
        raise err from None
    except ApiError:
        raise
    except Exception as e:  # unreadable input the engine did not classify: still the client's input
        from engine.vector_files import scrub

        log.warning("engine refused the inputs with %s: %s", type(e).__name__, e)
        raise Unprocessable(f"could not read the inputs: {type(e).__name__}: {scrub(str(e))[:300]}", field="inputs",
                            type_="input_raster_error") from None


MAX_BANDS = 64


def check_header(settings: Settings, path: Path, part: str, sandboxed: bool = False) -> dict:
    """Refuse a raster by its header (cells, bands, block size) before a pixel is read; with
    ``sandboxed`` (an ESRI ASCII grid, whose data type GDAL finds by reading it) in the sandbox."""
    from engine import api
    from service import sandbox

    head = (_engine(sandbox.run, settings, api.raster_header, path, part) if sandboxed
            else _engine(api.raster_header, path, part))
    if head["cells"] > settings.max_cells:
        raise LimitExceeded(f"the raster declares {head['width']} x {head['height']} = {head['cells']} cells, above "
                            f"the limit RUNOUT_MAX_CELLS = {settings.max_cells}", field=part, status=413)
    if head["block_cells"] > settings.max_cells:
        raise LimitExceeded(f"the raster declares blocks of {head['block_cells']} cells, above the limit "
                            f"RUNOUT_MAX_CELLS = {settings.max_cells}", field=part, status=413)
    if head["count"] > MAX_BANDS:
        raise LimitExceeded(f"the raster has {head['count']} bands; at most {MAX_BANDS} (band 1 is read)",
                            field=part, status=413)
    return head


def check_frames(settings: Settings, scn: Any, field_prefix: str = "") -> None:
    """Refuse, before any run, more output times than ``RUNOUT_MAX_FRAMES``."""
    sc = scn.scenario
    if sc.end_time > settings.max_end_time_s:
        raise LimitExceeded(f"end time {sc.end_time:g} s exceeds the limit RUNOUT_MAX_END_TIME_S = "
                            f"{settings.max_end_time_s:g} s", field=f"{field_prefix}scenario.end_time")
    frames = sc.end_time / sc.output_interval
    if frames > settings.max_frames:
        raise LimitExceeded(f"end_time / output_interval = {frames:.4g} output times, above the limit "
                            f"RUNOUT_MAX_FRAMES = {settings.max_frames}", field=f"{field_prefix}scenario.output_interval")


def check_limits(settings: Settings, scn: Any, info: dict) -> None:
    check_frames(settings, scn)
    cells = info.get("n_cells")
    if isinstance(cells, int) and cells > settings.max_cells:
        raise LimitExceeded(f"the DTM has {cells} cells, above the limit RUNOUT_MAX_CELLS = {settings.max_cells}",
                            field="dtm", status=413)
    n = info.get("n_particles")
    if isinstance(n, int) and n > settings.max_particles:
        raise LimitExceeded(f"the release gives {n} particles, above the limit RUNOUT_MAX_PARTICLES = "
                            f"{settings.max_particles}", field="numerics")
    crs = info.get("crs", "present")
    if not crs:
        raise Unprocessable("the DTM has no CRS; give a GeoTIFF in a projected CRS", field="dtm",
                            type_="input_raster_error")
    if info.get("crs_is_projected", info.get("projected", True)) is False:
        raise Unprocessable(f"the DTM's CRS {crs} is not projected (metres needed)", field="dtm",
                            type_="input_raster_error")


def inspect_scenario(settings: Settings, scn: Any, base_dir: Path) -> dict:
    """The inputs read and checked (``api.inspect``) in the input sandbox (``service/sandbox.py``):
    every vector file's features and vertices from its header first, the particles before they
    are made; then the limits of ``check_limits``."""
    from engine import api
    from service import sandbox

    check_frames(settings, scn)
    info = _engine(sandbox.run, settings, api.inspect, scn, Path(base_dir),
                   (settings.max_particles, "RUNOUT_MAX_PARTICLES"), (settings.max_features, "RUNOUT_MAX_FEATURES"),
                   (settings.max_vector_vertices, "RUNOUT_MAX_VECTOR_VERTICES")) or {}
    check_limits(settings, scn, info)
    return info


def canonical(scn: Any) -> str:
    from engine import config

    fn = getattr(config, "canonical_json", None)
    if fn is None:
        from engine import api

        fn = api.canonical_json
    return fn(scn)


def accept_job(settings: Settings, store: JobStore, dispatcher: Dispatcher, office: str, uploads: list[Upload],
               scenario_text: str, rerun: bool = False) -> tuple[dict, bool]:
    """Validate, store and queue a job. Returns (record, queued now)."""
    from engine.config import load_scenario

    raw, files = parse_scenario(scenario_text)
    match_files(files, uploads)
    limit = int(settings.max_upload_mb * 2**20)
    stage = store.new_staging()
    try:
        (stage / "inputs").mkdir()
        inputs: dict[str, dict] = {}
        kinds: dict[str, str] = {}
        for up in uploads:
            if up.part in PRJ_PARTS:
                continue
            kind = _save_part(settings, up, stage / "inputs", limit, inputs, raw)
            kinds[up.part] = kind
        for up in uploads:
            if up.part in PRJ_PARTS:
                base = up.part[:-len("_prj")]
                if kinds.get(base) != "asc":
                    raise Unprocessable(f"a .prj goes with an ESRI ASCII grid (.asc) uploaded as the part '{base}'",
                                        field=up.part, type_="input_raster_error")
                if (stage / "inputs" / f"{base}.prj").exists():
                    raise Unprocessable(f"the zip in the part '{base}' holds a .prj already", field=up.part,
                                        type_="input_raster_error")
                inputs[up.part] = _save(up, stage / "inputs" / f"{base}.prj", min(limit, MAX_PRJ_BYTES))
        scn = _engine(load_scenario, raw, stage)
        confine_inputs(scn, stage)
        info = inspect_scenario(settings, scn, stage)
        run_id = run_id_of(canonical(scn), {k: v["sha256"] for k, v in inputs.items()})
        job_id = scoped_id("job", office, run_id)
        existing = store.read_job(job_id)
        if existing is not None:
            return _existing(store, dispatcher, existing, rerun, settings)
        task_id = uuid.uuid4().hex
        rec = new_job_record(job_id, office, run_id, inputs, task_id, kind="job",
                             n_particles=info.get("n_particles"), n_cells=info.get("n_cells"),
                             crs=info.get("crs"), dimension=info.get("dimension"), model=info.get("model"))
        write_json_atomic(stage / "scenario.json", raw)
        write_json_atomic(stage / "job.json", rec)
        if not store.publish(stage, store.job_dir(job_id)):  # an identical submission won the race
            return _existing(store, dispatcher, store.read_job(job_id) or rec, rerun, settings)
    finally:
        remove_tree(stage)
    try:
        dispatcher.submit_job(job_id, task_id)
    except Exception as e:
        remove_tree(store.job_dir(job_id))
        log.error("queueing job %s failed: %s", job_id, e)
        raise Unavailable(f"the queue is not reachable: {type(e).__name__}", field=None) from None
    return rec, True


def _refused(part: str, head: bytes) -> Unprocessable:
    vec = "vectors as GeoJSON, GeoPackage, FlatGeobuf or a zipped Shapefile"
    ras = f"a GeoTIFF or an ESRI ASCII grid (.asc, its .prj zipped with it or as the part '{part}_prj')"
    what = (f"{ras}, or {vec}" if part in VECTOR_PARTS & RASTER_PARTS
            else vec if part in VECTOR_PARTS else ras)
    return Unprocessable(f"not {what} (file starts with {head[:4]!r})", field=part, type_="input_raster_error")


def _save_part(settings: Settings, up: Upload, folder: Path, limit: int, inputs: dict, raw: dict) -> str:
    """Save one upload into ``folder`` by its kind (read from its first bytes; a zip's members in
    the sandbox), check a raster's header, point the scenario key at it. Returns the kind."""
    from service import sandbox

    name, (sec, key) = PARTS[up.part]
    head = up.file.read(HEAD_BYTES)
    up.file.seek(0)
    kind = _kind(head)
    if kind == "zip" and up.part in RASTER_PARTS:
        inputs[up.part] = _save(up, folder / f"{up.part}.zip", limit)
        if _engine(sandbox.run, settings, unzip_ascii_grid, folder / f"{up.part}.zip", folder / f"{up.part}.asc",
                   folder / f"{up.part}.prj", limit, up.part):
            (folder / f"{up.part}.zip").unlink()
            kind, name = "asc", f"{up.part}.asc"
        elif up.part not in VECTOR_PARTS:
            raise _refused(up.part, head)
        else:
            name = f"{up.part}.zip"
            if up.part in ("release", "observed"):
                key = "polygon"
    elif up.part in VECTOR_PARTS and kind in VECTOR_KINDS:
        name = f"{up.part}.{VECTOR_KINDS[kind]}"
        if up.part in ("release", "observed"):
            key = "polygon"
    elif kind == "asc" and up.part in RASTER_PARTS:
        name = f"{up.part}.asc"
    elif kind != "tiff" or up.part not in RASTER_PARTS:
        raise _refused(up.part, head)
    if up.part not in inputs:
        inputs[up.part] = _save(up, folder / name, limit)
    if kind in ("tiff", "asc"):
        check_header(settings, folder / name, up.part, sandboxed=kind == "asc")
    _set_input(raw, sec, key, f"inputs/{name}")
    if up.part == "release" and key == "polygon" and kind == "json":
        _release_geojson(settings, folder / name, raw)
    return kind


def _stuck(store: JobStore, dispatcher: Dispatcher, rec: dict, settings: Settings | None) -> bool:
    """An unfinished job no task or worker is working on (its task left the broker, or its
    worker's heartbeat stopped)."""
    stale = settings.stale_after if settings is not None else 35.0
    if rec["status"] == RUNNING:
        return store.heartbeat_age(rec["id"], rec) > stale
    if rec["status"] == ACCEPTED:
        live = getattr(dispatcher, "live_task_ids", None)
        if live is None:
            return False
        try:
            return rec.get("task_id") not in live()
        except Exception:  # the broker is unreachable: queueing would fail anyway
            return False
    return False


def _existing(store: JobStore, dispatcher: Dispatcher, rec: dict, rerun: bool,
              settings: Settings | None = None) -> tuple[dict, bool]:
    if not rerun:
        return rec, False
    if rec["status"] not in TERMINAL:
        if not _stuck(store, dispatcher, rec, settings):
            return rec, False
        from worker.sweep import requeue

        st, tok, tid = rec["status"], rec.get("attempt_token"), rec.get("task_id")
        try:
            new = requeue(store, dispatcher, rec["id"], "rerun=true on a stuck job",
                          lambda r: r.status == st and r.attempt_token == tok and r.task_id == tid)
        except Exception as e:
            raise _later(e) from None
        return (new, True) if new is not None else (store.read_job(rec["id"]) or rec, False)
    task_id = uuid.uuid4().hex
    remove_tree(store.job_dir(rec["id"]) / "outputs")
    rec, _ = store.change_job(rec["id"], lambda r: jobs.rerun(r, task_id))
    try:
        dispatcher.submit_job(rec["id"], task_id)
    except Exception as e:
        raise _later(e) from None
    return rec, True


def _later(e: Exception) -> Unavailable:
    log.error("queueing a rerun failed: %s", e)
    return Unavailable(f"the queue is not reachable ({type(e).__name__}); the job is kept as accepted and queued "
                       "by the workers' sweep once the queue is back", field=None)
