"""Cold start and output cost (a benchmark, not a test).

    python benchmarks/bench_cold_start.py [--out benchmarks/results/cold_start.json] [--base /path/to/old/checkout]
                                          [--threads 1]
    python benchmarks/bench_cold_start.py --floor [--base /path/to/old/checkout] [--runs 5]
                                          [--out benchmarks/results/process_floor.json]

The process floor (``--floor``, issue 18 item 5): ``runout run`` (``python -m runout.cli``, the
console script's module) of the warm-up's 2D scene ``2d-one-phase-walls-voellmy-fd`` (40 nodes,
2 steps) written as a TOML, with the default products and with ``report.snapshots = false`` and
``quicklook = false``, and of the same scene dry (``pore_pressure = "none"``, no draining zone),
in fresh subprocesses on a warm Numba cache (one discarded run first, a cache folder per
checkout), this checkout and ``--base`` in turn, ``--runs`` each: median wall and CPU (user +
system of the child) seconds, with the load average before each run. Then, on this checkout,
where one process's CPU goes (``FLOOR_PARTS``: the stages of ``runout run`` timed with
``time.process_time`` in one interpreter, median of 3).

Cold start: in fresh subprocesses, ``runout run`` of ``scenarios/dam_break_1d.toml`` and of
``scenarios/incline_voellmy.toml --fidelity screening``, each first with an empty temporary
``NUMBA_CACHE_DIR`` (cold: every kernel compiled) and then again with the same folder (warm:
kernels loaded from the cache); then ``runout warmup`` with an empty cache (cold) and again
(warm), and both runs once more on the cache the warm-up filled, counting the cache index files
they added (0: the warm-up compiled everything those runs need). Seconds are the subprocess's
wall time (interpreter start, imports, compilation or cache loading, simulation, outputs) and
the engine's own ``wall_s`` (simulation and products), with the subprocess's CPU seconds (user +
system; less sensitive than wall time to other load on a shared machine, recorded as the load
average at start and end).

Output cost: ``incline_voellmy`` at screening fidelity with ``output_interval`` 0.5 s (many
output frames) and 10 s (few), in a subprocess on a warm cache: peak resident memory
(``resource.getrusage``), the size of ``snapshots.nc`` and the seconds spent writing it. With
``--base`` the same is measured on another checkout (the code before snapshots were streamed),
for comparison.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.bench_rhs import emit, machine  # noqa: E402

CASES = [
    ("dam_break_1d", ["scenarios/dam_break_1d.toml"]),
    ("incline_voellmy_screening", ["scenarios/incline_voellmy.toml", "--fidelity", "screening"]),
]


THREADS = {"n": 1}


def _env(cache: Path, repo: Path = ROOT) -> dict:
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = str(cache)
    env["NUMBA_NUM_THREADS"] = str(THREADS["n"])
    env["PYTHONPATH"] = str(repo)
    env.pop("RUNOUT_WARMUP", None)
    return env


def _index_files(cache: Path) -> set[Path]:
    return set(cache.rglob("*.nbi"))


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_cli(args: list[str], cache: Path, work: Path) -> dict:
    """``runout <args>`` in a fresh interpreter; its wall time and what it printed."""
    before = _index_files(cache)
    c0 = _children_cpu()
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "engine.cli", *args], cwd=ROOT, env=_env(cache),
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    cpu = _children_cpu() - c0
    if p.returncode != 0:
        raise RuntimeError(f"runout {' '.join(args)} failed:\n{p.stderr[-3000:]}")
    out = {"process_s": round(wall, 3), "process_cpu_s": round(cpu, 3),
           "cache_index_files_added": len(_index_files(cache) - before)}
    try:
        summary = json.loads(p.stdout)
        out["engine_wall_s"] = round(summary["wall_s"], 3)
        out["n_steps"] = summary["n_steps"]
    except (json.JSONDecodeError, KeyError, TypeError):
        out["printed_s"] = float(p.stdout.strip().splitlines()[-1])
    return out


def cold_start(work: Path) -> dict:
    res: dict = {"runs": {}}
    for name, args in CASES:
        cache = Path(tempfile.mkdtemp(prefix="numba-", dir=work))
        r = {}
        for state in ("cold", "warm"):
            out = work / f"{name}-{state}"
            r[state] = run_cli(["run", *args, "--out", str(out), "--quiet"], cache, work)
            print(name, state, r[state], file=sys.stderr, flush=True)
        res["runs"][name] = r
    cache = Path(tempfile.mkdtemp(prefix="numba-warmup-", dir=work))
    wu = {}
    for state in ("cold", "warm"):
        wu[state] = run_cli(["warmup", "--quiet"], cache, work)
        print("warmup", state, wu[state], file=sys.stderr, flush=True)
    after = {}
    for name, args in CASES:
        after[name] = run_cli(["run", *args, "--out", str(work / f"{name}-after-warmup"), "--quiet"], cache, work)
        print(name, "after warm-up", after[name], file=sys.stderr, flush=True)
    res["warmup"] = wu
    res["runs_after_warmup"] = after
    return res


OUTPUT_PROBE = r"""
import json, resource, sys, time
from pathlib import Path
from engine import api, io
from engine.config import load_scenario

interval, out = float(sys.argv[1]), Path(sys.argv[2])
spent = [0.0]

def timed(f):
    def g(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            spent[0] += time.perf_counter() - t
    return g

if hasattr(io, "SnapshotWriter"):  # streamed: the writer's own calls, summed over the run
    W = io.SnapshotWriter
    for m in ("__init__", "start", "frame", "close"):
        setattr(W, m, timed(getattr(W, m)))
    mode = "streamed"
else:  # held in memory, written at the end
    io.write_netcdf = timed(io.write_netcdf)
    mode = "in memory, written at the end"
scn = load_scenario(Path("scenarios/incline_voellmy.toml"))
scn.numerics.fidelity = "screening"
scn.scenario.output_interval = interval
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
s = api.run(scn, Path("scenarios"), out)
wall = time.perf_counter() - t
ru = resource.getrusage(resource.RUSAGE_SELF)  # before reading the file back
nc = out / "snapshots.nc"
import h5py
with h5py.File(nc) as f:
    frames = int(f["time"].shape[0])
print(json.dumps({"mode": mode, "output_interval_s": interval, "frames": frames,
                  "sim_time_s": s["sim_time_s"], "run_s": round(wall, 3),
                  "process_cpu_s": round(ru.ru_utime + ru.ru_stime, 3),
                  "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                  "rss_before_run_mb": round(rss0 / 1024, 1),
                  "snapshots_nc_mb": round(nc.stat().st_size / 2**20, 3),
                  "snapshots_write_s": round(spent[0], 3)}))
"""


def _probe(repo: Path, cache: Path, interval: float, work: Path) -> dict:
    out = Path(tempfile.mkdtemp(prefix="out-", dir=work)) / "o"
    p = subprocess.run([sys.executable, "-c", OUTPUT_PROBE, str(interval), str(out)], cwd=repo,
                       env=_env(cache, repo), capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-3000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def output_cost(repo: Path, work: Path) -> list[dict]:
    """Few and many output frames, on a cache warmed by a first (discarded) run."""
    cache = Path(tempfile.mkdtemp(prefix="numba-out-", dir=work))
    _probe(repo, cache, 10.0, work)
    rows = [_probe(repo, cache, interval, work) for interval in (10.0, 0.5)]
    for r in rows:
        print(repo, r, file=sys.stderr, flush=True)
    return rows


def floor_scenes(work: Path) -> dict[str, Path]:
    """The tiny scenes of the process floor as TOML files (see the module docstring)."""
    import copy

    import tomli_w

    from engine.warmup import SCENARIOS

    base = copy.deepcopy(SCENARIOS["2d-one-phase-walls-voellmy-fd"])
    dry = copy.deepcopy(base)
    dry["model"]["pore_pressure"] = {"model": "none"}
    dry["zones"].pop("permeable")
    dry["release"].pop("p_rel")
    off = {"snapshots": False, "quicklook": False}
    scenes = {"default_products": base, "no_snapshots_no_quicklook": {**base, "report": off},
              "dry_default_products": dry, "dry_no_snapshots_no_quicklook": {**dry, "report": off}}
    out = {}
    for name, d in scenes.items():
        out[name] = work / f"{name}.toml"
        out[name].write_text(tomli_w.dumps(d))
    return out


def _floor_run(repo: Path, cache: Path, scene: Path, out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one ``runout run`` in a fresh interpreter."""
    c0 = _children_cpu()
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "runout.cli", "run", str(scene), "--out", str(out), "--quiet",
                        "--overwrite"], cwd=repo, env=_env(cache, repo), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"runout run {scene} in {repo} failed:\n{p.stderr[-3000:]}")
    return wall, _children_cpu() - c0


FLOOR_PARTS = r"""
import json, sys, time
from pathlib import Path
T = [("start", time.process_time())]
def mark(n):
    T.append((n, time.process_time()))
import numpy; mark("numpy")
import runout.cli; mark("runout.cli and engine.cli")
runout.cli.build_parser(); mark("the command's parser (service.cli, engine.calibrate: the scenario models, pydantic)")
from engine.config import load_scenario
scn = load_scenario(Path(sys.argv[1])); mark("load_scenario")
import numba; mark("numba import")
from engine import api; mark("engine.api import (engine modules, their kernels' dispatchers)")
import engine
engine.start_numba()
mark("engine.start_numba (the cached kernels' loader)")
from engine import io, maps
sp = {}
def timed(owner, name, label):
    f = getattr(owner, name)
    def g(*a, **k):
        t = time.process_time()
        try:
            return f(*a, **k)
        finally:
            sp[label] = sp.get(label, 0.0) + time.process_time() - t
    setattr(owner, name, g)
timed(api, "build_scene", "scene")
timed(api, "simulate", "simulation (kernels loaded from the cache, steps)")
timed(io, "write_cog", "COGs (rasterio's import in the first)")
timed(maps, "write_quicklook_map", "quicklook.png")
for m in ("__init__", "start", "frame", "close"):
    timed(io.SnapshotWriter, m, "snapshots.nc (h5netcdf's import in the first)")
api.run(scn, None, Path(sys.argv[2]))
mark("api.run")
parts = {n: round(t - T[i][1], 4) for i, (n, t) in enumerate(T[1:])}
parts["api.run: of which"] = {k: round(v, 4) for k, v in sp.items()}
parts["total (after the interpreter's start)"] = round(T[-1][1], 4)
print(json.dumps(parts))
"""


def floor_parts(repo: Path, cache: Path, scene: Path, work: Path, n: int = 3) -> dict:
    rows = []
    for _ in range(n):
        out = Path(tempfile.mkdtemp(prefix="parts-", dir=work)) / "o"
        p = subprocess.run([sys.executable, "-c", FLOOR_PARTS, str(scene), str(out)], cwd=repo,
                           env=_env(cache, repo), capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(p.stderr[-3000:])
        rows.append(json.loads(p.stdout.strip().splitlines()[-1]))

    def med(vals):
        return round(statistics.median(vals), 4)

    out = {}
    for k, v in rows[0].items():
        if isinstance(v, dict):
            out[k] = {kk: med([r[k][kk] for r in rows]) for kk in v}
        else:
            out[k] = med([r[k] for r in rows])
    return out


def process_floor(base: Path | None, runs: int, work: Path) -> dict:
    scenes = floor_scenes(work)
    repos = {"after": ROOT} | ({"before": base} if base else {})
    caches = {k: Path(tempfile.mkdtemp(prefix=f"numba-floor-{k}-", dir=work)) for k in repos}
    res: dict = {}
    for name, scene in scenes.items():
        for k, repo in repos.items():  # warm each checkout's cache on this scene (discarded)
            _floor_run(repo, caches[k], scene, work / f"warm-{k}-{name}")
        rec = {k: {"wall_s": [], "cpu_s": [], "load_avg_1m": []} for k in repos}
        for i in range(runs):
            for k, repo in repos.items():  # in turn
                rec[k]["load_avg_1m"].append(round(os.getloadavg()[0], 2))
                w, c = _floor_run(repo, caches[k], scene, work / f"{k}-{name}-{i}")
                rec[k]["wall_s"].append(round(w, 3))
                rec[k]["cpu_s"].append(round(c, 3))
        res[name] = {k: {"median_wall_s": round(statistics.median(r["wall_s"]), 3),
                         "median_cpu_s": round(statistics.median(r["cpu_s"]), 3), **r} for k, r in rec.items()}
        print(name, {k: (v["median_wall_s"], v["median_cpu_s"]) for k, v in res[name].items()}, file=sys.stderr,
              flush=True)
    res["parts_cpu_s"] = {name: floor_parts(ROOT, caches["after"], scenes[name], work)
                          for name in ("default_products", "dry_no_snapshots_no_quicklook")}
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None, help="JSON file to write (default: print)")
    ap.add_argument("--base", default=None, help="another checkout to measure the output cost on (before)")
    ap.add_argument("--skip-cold", action="store_true")
    ap.add_argument("--floor", action="store_true", help="measure the process floor instead (see the docstring)")
    ap.add_argument("--runs", type=int, default=5, help="runs of each checkout per scene (--floor)")
    ap.add_argument("--threads", type=int, default=1,
                    help="NUMBA_NUM_THREADS of the runs (default 1: on a shared machine two threads "
                    "oversubscribed by other work make small runs many times slower)")
    a = ap.parse_args(argv)
    THREADS["n"] = a.threads
    res: dict = {"machine": machine(), "numba_num_threads": a.threads,
                 "load_average_at_start": list(os.getloadavg())}
    with tempfile.TemporaryDirectory(prefix="bench-cold-") as tmp:
        work = Path(tmp)
        if a.floor:
            res["process_floor"] = process_floor(Path(a.base).resolve() if a.base else None, a.runs, work)
            res["base"] = a.base
            res["load_average_at_end"] = list(os.getloadavg())
            emit(res, a.out)
            return 0
        if not a.skip_cold:
            res["cold_start"] = cold_start(work)
        elif a.out and Path(a.out).is_file():  # keep the cold-start figures of an earlier run
            old = json.loads(Path(a.out).read_text())
            if "cold_start" in old:
                res["cold_start"] = old["cold_start"]
                res["cold_start_load_average"] = [old.get("load_average_at_start"), old.get("load_average_at_end")]
        res["output_cost"] = {"after": output_cost(ROOT, work)}
        if a.base:
            res["output_cost"]["before"] = output_cost(Path(a.base).resolve(), work)
            res["output_cost"]["before_repo"] = "the checkout before snapshots were streamed"
    res["load_average_at_end"] = list(os.getloadavg())
    emit(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
