"""Dependencies point one way: rasterio and xarray only in the input layer, engine/crs.py (CRSs),
engine/io.py (rasters) and engine/gis.py (vector files), which import each other one way
(crs <- io <- gis);
the engine never imports the service or the worker; the service never imports the numerics
(engine.solver, numba) nor the worker's Celery tasks module directly at import time."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_engine_io_boundary():
    for f in (ROOT / "engine").glob("*.py"):
        mods = _imports(f)
        # engine/crs.py builds rasterio CRS objects (it was split out of io.py and gis.py, which
        # imported each other for it): the input layer's third module
        if f.name not in ("io.py", "gis.py", "crs.py"):
            assert not any(m.split(".")[0] in ("rasterio", "xarray", "h5netcdf", "affine") for m in mods), f
        assert not any(m.split(".")[0] in ("service", "worker", "fastapi", "celery") for m in mods), f


def test_the_input_layer_points_one_way():
    """CRS, rasters, vectors: ``engine.crs`` <- ``engine.io`` <- ``engine.gis``, counting imports
    inside functions. io and gis do not import each other both ways (the old io imported
    ``engine.gis.crs_of_raster`` and gis ``engine.io.read_to_grid``), and crs imports neither."""
    io_mods = _imports(ROOT / "engine" / "io.py")
    gis_mods = _imports(ROOT / "engine" / "gis.py")
    crs_mods = _imports(ROOT / "engine" / "crs.py")
    assert not ("engine.gis" in io_mods and "engine.io" in gis_mods), "engine.io and engine.gis import each other"
    assert "engine.gis" not in io_mods, io_mods
    assert "engine.io" in gis_mods and "engine.crs" in gis_mods and "engine.crs" in io_mods
    assert not crs_mods & {"engine.io", "engine.gis", "engine.scene"}, crs_mods
    # the scene reads its inputs through one reader (engine.gis.InputReader), not io and gis in turn
    assert "engine.io" not in _imports(ROOT / "engine" / "scene.py")


def test_the_runout_command_sits_above_engine_and_service():
    """``runout/cli.py`` composes the engine's commands and the service's; it is the only module
    that imports both, and nothing imports it back."""
    mods = _imports(ROOT / "runout" / "cli.py")
    assert "engine.cli" in mods and "service.cli" in mods
    for pkg in ("engine", "service", "worker"):
        for f in (ROOT / pkg).glob("*.py"):
            assert not any(m.split(".")[0] == "runout" for m in _imports(f)), f


def test_service_does_not_import_numerics():
    for f in (ROOT / "service").glob("*.py"):
        mods = _imports(f)
        assert not any(m.split(".")[0] in ("numba",) or m.startswith("engine.solver") or
                       m.startswith("engine.sph") or m.startswith("engine.twophase") for m in mods), f


def test_worker_uses_the_engine_through_its_api():
    """... and every raster goes through the engine's one COG writer (engine.io.write_cog):
    neither the worker nor the service opens rasters with rasterio itself."""
    for f in [*(ROOT / "worker").glob("*.py"), *(ROOT / "service").glob("*.py")]:
        assert "rasterio" not in {m.split(".")[0] for m in _imports(f)}, f
    for f in (ROOT / "worker").glob("*.py"):
        mods = _imports(f)
        assert not any(m.startswith("engine.solver") or m.startswith("engine.sph") for m in mods), f
        assert not any(m.split(".")[0] == "service" for m in mods), f


def test_validating_a_scenario_does_not_load_numba():
    """The law tables' parameter models sit apart from their kernels (engine/law_params.py):
    ``load_scenario`` validates every shipped scenario, laws included, without importing Numba."""
    import subprocess
    import sys

    code = ("import sys, pathlib\n"
            "from engine.config import load_scenario\n"
            "paths = sorted(pathlib.Path('scenarios').glob('*.toml'))\n"
            "assert paths\n"
            "for p in paths:\n"
            "    load_scenario(p)\n"
            "print(len(paths), 'numba' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    n, loaded = out.stdout.split()
    assert int(n) >= 5 and loaded == "False", out.stdout
    assert "numba" not in {m.split(".")[0] for m in _imports(ROOT / "engine" / "law_params.py")}


def test_a_run_imports_only_what_its_products_need(tmp_path):
    """The process floor (issue 18 item 5): a run with ``report.snapshots = false`` and
    ``quicklook = false`` imports neither the plotting library, nor xarray / h5netcdf / h5py,
    nor the service stack, nor boto3 (which rasterio would import for S3 sessions the engine
    refuses: ``engine.io.load_rasterio``); with the defaults, h5netcdf and Pillow are imported
    (the snapshots and the quicklook use them) and still not the plotting library
    (``engine.render`` draws the quicklook). boto3 stays importable afterwards. (scipy.linalg
    is not counted here: the entrainment kernels' cached environment imports
    ``numba.np.arraymath``, which imports it; the dry runs of the next test do not.)"""
    import subprocess
    import sys

    code = ("import sys, json, copy\n"
            "from engine import api\n"
            "from engine.config import load_scenario\n"
            "from engine.warmup import SCENARIOS\n"
            "d = copy.deepcopy(SCENARIOS['2d-entrainment'])\n"
            "d['report'] = {'snapshots': sys.argv[1] == '1', 'quicklook': sys.argv[1] == '1'}\n"
            "api.run(load_scenario(d), None, sys.argv[2])\n"
            "names = ('matplotlib', 'xarray', 'h5netcdf', 'h5py', 'boto3', 'botocore', 'fastapi', 'celery', 'uvicorn',"
            " 'service', 'worker', 'PIL')\n"
            "loaded = sorted(n for n in names if n in sys.modules)\n"
            "try:\n"
            "    import boto3  # noqa: F401\n"
            "    boto = 'importable'\n"
            "except ImportError as e:\n"
            "    boto = 'absent' if 'No module named' in str(e) else 'blocked'\n"
            "print(json.dumps([loaded, boto, 'rasterio' in sys.modules]))\n")
    import json

    runs = {}
    for products in ("0", "1"):
        out = subprocess.run([sys.executable, "-c", code, products, str(tmp_path / f"out{products}")], cwd=ROOT,
                             capture_output=True, text=True, check=True)
        runs[products] = json.loads(out.stdout.strip().splitlines()[-1])
    loaded, boto, rio = runs["0"]
    assert rio and loaded == [], runs
    assert boto in ("importable", "absent"), boto
    loaded, _, _ = runs["1"]
    assert "PIL" in loaded and "h5netcdf" in loaded and "boto3" not in loaded, loaded
    assert not {"matplotlib", "xarray", "fastapi", "celery", "uvicorn", "service", "worker"} & set(loaded), loaded


RUN_CLI = """
import contextlib, io, json, sys
import runout.cli
with contextlib.redirect_stdout(io.StringIO()):
    rc = runout.cli.main(["run", sys.argv[1], "--out", sys.argv[2], "--quiet"])
names = ("matplotlib", "xarray", "h5netcdf", "h5py", "scipy.linalg", "celery", "fastapi", "uvicorn", "starlette",
         "redis", "kombu", "boto3", "PIL", "rasterio", "numba")
print(json.dumps([rc, sorted(n for n in names if n in sys.modules)]))
"""


def test_the_runout_command_imports_only_what_its_products_need(tmp_path):
    """``runout run`` (the console script's ``runout.cli.main``, which also registers the
    service's subcommands) of a dry 2D and a dry 1D scene, in fresh interpreters: without
    snapshots none of the plotting library, xarray, h5netcdf / h5py, scipy.linalg (the cached
    kernels load without Numba's compiler registries: ``engine.start_numba``), the service
    stack (Celery, FastAPI, uvicorn, Redis) or boto3 is imported; with the default products
    only h5netcdf / h5py (snapshots.nc) and Pillow (quicklook.png) are added, still not the
    plotting library. The numerics (Numba) and the rasters (rasterio) are imported in every
    case: a run needs them."""
    import json
    import subprocess
    import sys

    import tomli_w

    dry_2d = {"scenario": {"name": "dry-2d", "dimension": 2, "end_time": 0.04, "output_interval": 0.02},
              "terrain": {"kind": "plane", "slope_deg": 25.0, "length": 20.0, "width": 6.0, "cell": 0.5},
              "release": {"box": {"x": [1.0, 4.0], "y": [-1.5, 1.5], "thickness": 0.5}},
              "model": {"rheology": {"law": "voellmy", "mu": 0.2, "xi": 500.0}, "pore_pressure": {"model": "none"}},
              "numerics": {"particles": 40}}
    dry_1d = {"scenario": {"name": "dry-1d", "dimension": 1, "end_time": 0.04, "output_interval": 0.02},
              "terrain": {"kind": "plane", "slope_deg": 20.0, "length": 20.0, "cell": 0.5},
              "release": {"box": {"x": [1.0, 5.0], "thickness": 1.0}},
              "model": {"rheology": {"law": "voellmy", "mu": 0.2, "xi": 500.0}, "pore_pressure": {"model": "none"}},
              "numerics": {"particles": 30}}
    always = {"numba", "rasterio"}
    never = {"matplotlib", "xarray", "scipy.linalg", "celery", "fastapi", "uvicorn", "starlette", "redis", "kombu",
             "boto3"}
    for name, d in (("2d", dry_2d), ("1d", dry_1d)):
        for snapshots in (False, True):
            scn = tmp_path / f"{name}-{snapshots}.toml"
            scn.write_text(tomli_w.dumps({**d, "report": {"snapshots": snapshots}}))
            out = subprocess.run([sys.executable, "-c", RUN_CLI, str(scn), str(tmp_path / f"out-{name}-{snapshots}")],
                                 cwd=ROOT, capture_output=True, text=True, check=True)
            rc, loaded = json.loads(out.stdout.strip().splitlines()[-1])
            assert rc == 0 and (tmp_path / f"out-{name}-{snapshots}" / "quicklook.png").is_file(), out.stderr
            assert always <= set(loaded) and not never & set(loaded), (name, snapshots, loaded)
            assert "PIL" in loaded
            assert ({"h5netcdf", "h5py"} <= set(loaded)) is snapshots, (name, snapshots, loaded)


START_NUMBA = """
import copy, json, sys
import numpy as np
import engine.scene
if sys.argv[1] == "stock":
    engine.scene.start_numba = lambda: None
from engine import api
from engine.config import load_scenario
from engine.warmup import SCENARIOS
out = {}
for name in ("1d-two-phase-fd-drag", "2d-one-phase-walls-voellmy-fd"):
    scene, rec, res, choice = api.simulate_scenario(load_scenario(copy.deepcopy(SCENARIOS[name])))
    out[name] = [rec.max_depth.tolist(), rec.max_speed.tolist(), rec.rows]
registries = "numba.np.arraymath" in sys.modules
from numba import njit
@njit
def f(a):  # a compilation after the cached loads: np.sort and np.dot need the registries and BLAS
    return np.dot(np.sort(a), a)
print(json.dumps([registries, float(f(np.arange(4.0))), out]))
"""


def test_cached_kernels_load_without_the_compiler_registries():
    """``engine.start_numba`` (called by ``build_scene``): a process loads its cached kernels
    without Numba's compiler registries (``numba.np.arraymath`` not imported by a two-phase FD
    run and a 2D one-phase FD run between walls), and the peak depth, peak speed and time
    series are bit-identical to a process whose loads refresh the target as Numba's own loader
    does; a kernel compiled afterwards (np.sort, np.dot) still compiles and gives the exact
    14.0 (sorted [0, 1, 2, 3] dotted with itself)."""
    import json
    import subprocess
    import sys

    runs = {}
    for mode in ("stock", "lazy"):
        p = subprocess.run([sys.executable, "-c", START_NUMBA, mode], cwd=ROOT, capture_output=True, text=True,
                           check=True)
        runs[mode] = json.loads(p.stdout.strip().splitlines()[-1])
    assert runs["stock"][0] is True and runs["lazy"][0] is False, (runs["stock"][0], runs["lazy"][0])
    assert runs["lazy"][1] == runs["stock"][1] == 14.0
    assert runs["lazy"][2] == runs["stock"][2]


def test_worker_modules_import_one_way():
    """``worker/sweep.py`` uses the dispatcher (``worker.dispatch``: ``Dispatcher``,
    ``broker_task_ids``) and the schedules' recovery; ``worker/dispatch.py`` imports neither
    back. No two worker modules import each other, counting imports inside functions and under
    TYPE_CHECKING."""
    graph = {}
    for f in (ROOT / "worker").glob("*.py"):
        tree = ast.parse(f.read_text())
        mods = _imports(f)
        for node in ast.walk(tree):  # ``from worker import jobs`` names the module worker.jobs
            if isinstance(node, ast.ImportFrom) and node.module == "worker":
                mods |= {f"worker.{a.name}" for a in node.names}
        graph[f"worker.{f.stem}"] = {m for m in mods if m.startswith("worker.")}
    assert "worker.dispatch" in graph["worker.sweep"] and "worker.schedules" in graph["worker.sweep"]
    assert not graph["worker.dispatch"] & {"worker.sweep", "worker.schedules", "worker.tasks"}, graph["worker.dispatch"]

    def reach(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for m in graph.get(todo.pop(), ()):
                if m not in seen:
                    seen.add(m)
                    todo.append(m)
        return seen

    cycles = sorted(m for m in graph if m in reach(m))
    assert not cycles, cycles
