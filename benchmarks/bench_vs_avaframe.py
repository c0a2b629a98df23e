"""Speed and runout against AvaFrame com1DFA on one synthetic incline (a benchmark, not a test).

    python benchmarks/bench_vs_avaframe.py [--repeat 3] [--mu 0.2 --xi 1000] [--case2]
        [--fidelity standard] [--engine-args numerics.cfl=0.2 ...] [--threads N]
        [--skip-avaframe] [--venv DIR] [--peers DIR] [--out benchmarks/results/vs_avaframe.json]

The peer is AvaFrame 2.1 (com1DFA, Voellmy), run through the peer scripts
``make_synthetic_dem.py`` and ``avaframe_case.py`` found in ``--peers`` (default
``<repo>/../shared/peers``). AvaFrame is a measuring tool here, not a project dependency: it is
installed (``pip install avaframe==2.1 pyshp``) into its own virtual environment ``--venv``
(default ``${XDG_CACHE_HOME:-~/.cache}/runout-bench/avaframe-2.1``) when that one lacks it.

Case: a 30 deg incline of 1000 m (plan), a circular transition of radius 200 m, 1000 m of flat,
400 m wide on 5 m cells; a release of 100 m x 80 m (x 50-150 m, y 160-240 m), 2 m thick normal
to the bed; Voellmy mu / xi; up to 300 s, both stopping once the kinetic energy falls below 1 %
of its peak. This engine gets the same DEM as a GeoTIFF (EPSG:32633, origin 0, 0) and a scenario
with ``solid_fraction = 1`` (dry: friction on the total normal stress, as AvaFrame's).

Both are timed the same way: the wall time of the whole process (``time.perf_counter`` around
``subprocess.run``: interpreter start, imports, Numba's cache load or compilation, reading,
simulating, writing), alternating AvaFrame and this engine ``--repeat`` times; the medians and
their ratio (speed-up = AvaFrame / this engine) are reported. Runout, for both alike: the far
edge of the farthest cell whose peak flow thickness exceeds 0.1 m, minus the upslope edge of
the release (x = 50 m), horizontal along x (this engine: ``max_depth.tif``; AvaFrame: what
``avaframe_case.py`` reports from its ``pft`` raster, with the same definition).

Writes JSON (machine, threads, per case: both runouts, every wall time, medians, speed-up,
runout difference in %, particles and steps) to ``--out`` and prints it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
AVAFRAME = "avaframe==2.1"
RELEASE = (50.0, 150.0, 160.0, 240.0)  # x_min, x_max, y_min, y_max (m), from make_synthetic_dem.py
REL_TH = 2.0
THRESHOLD = 0.1  # peak flow thickness of the runout footprint (m)
CASE2 = (0.4, 500.0)


def default_venv() -> Path:
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "runout-bench" / "avaframe-2.1"


def ensure_avaframe(venv: Path) -> Path:
    """The venv's python, with AvaFrame 2.1 installed into it first if it lacks it."""
    py = venv / "bin" / "python"
    check = "import importlib.metadata as m, shapefile; print(m.version('avaframe'))"
    if py.exists():
        r = subprocess.run([str(py), "-c", check], capture_output=True, text=True)
        if r.returncode == 0 and r.stdout.strip() == "2.1":
            return py
    print(f"installing {AVAFRAME} into {venv} (a few minutes)...", file=sys.stderr)
    if not py.exists():
        venv.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(py), "-m", "pip", "install", "--quiet", AVAFRAME, "pyshp"], check=True)
    subprocess.run([str(py), "-c", check], check=True, capture_output=True)
    return py


def make_case(peers: Path, work: Path) -> Path:
    """The peers' DEM (dem.asc) and this engine's copy of it as a GeoTIFF (dem.tif)."""
    import rasterio

    case = work / "case"
    subprocess.run([sys.executable, str(peers / "make_synthetic_dem.py"), "--out", str(case), "--rcirc", "200"],
                   check=True, capture_output=True, text=True)
    with rasterio.open(case / "dem.asc") as src:
        z = src.read(1).astype("float32")
        prof = dict(driver="GTiff", width=src.width, height=src.height, count=1, dtype="float32",
                    crs="EPSG:32633", transform=src.transform, nodata=-9999.0)
    with rasterio.open(case / "dem.tif", "w", **prof) as dst:
        dst.write(z, 1)
    return case


def _value(text: str):
    """A command-line value as TOML would read it (number, bool, string, array)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def engine_scenario(case: Path, mu: float, xi: float, fidelity: str, threads: int | None,
                    extra: list[str]) -> Path:
    """This engine's scenario of the case; ``extra`` are ``dotted.key=value`` overrides."""
    import tomli_w

    x0, x1, y0, y1 = RELEASE
    scn: dict = {
        "scenario": {"name": f"vs-avaframe-mu{mu:g}-xi{xi:g}", "end_time": 300.0, "output_interval": 2.0,
                     "dimension": 2},
        "terrain": {"dtm": "dem.tif"},
        "release": {"box": {"x": [x0, x1], "y": [y0, y1], "thickness": REL_TH}, "solid_fraction": 1.0,
                    "p_rel": 0.0},
        "model": {"phases": 1, "rheology": {"law": "voellmy", "mu": mu, "xi": xi},
                  "pore_pressure": {"model": "none"}},
        "numerics": {"fidelity": fidelity, "stop_ke_fraction": 0.01},
    }
    if threads:
        scn["numerics"]["threads"] = threads
    for kv in extra:
        key, _, val = kv.partition("=")
        if not _:
            raise SystemExit(f"--engine-args: expected dotted.key=value, got {kv!r}")
        d = scn
        parts = key.strip().split(".")
        for k in parts[:-1]:
            d = d.setdefault(k, {})
        d[parts[-1]] = _value(val.strip())
    path = case / f"engine_mu{mu:g}_xi{xi:g}.toml"
    path.write_text(tomli_w.dumps(scn))
    return path


def runout_of_raster(path: Path) -> float:
    """Far edge of the farthest cell with peak thickness > 0.1 m, minus the release's upslope edge."""
    import rasterio

    with rasterio.open(path) as ds:
        a = ds.read(1, masked=True).filled(0.0).astype(float)
        t = ds.transform
    cols = np.nonzero((np.nan_to_num(a) > THRESHOLD).any(axis=0))[0]
    if cols.size == 0:
        return 0.0
    far_edge = t.c + t.a * (cols.max() + 1) if t.a > 0 else t.c + t.a * cols.min()
    return float(far_edge - RELEASE[0])


def _json_line(text: str) -> dict:
    for line in reversed(text.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError("no JSON line in the output")


def run_avaframe(py: Path, peers: Path, case: Path, out: Path, mu: float, xi: float) -> tuple[float, dict]:
    x0, x1, y0, y1 = RELEASE
    args = [str(py), str(peers / "avaframe_case.py"), "--dem", str(case / "dem.asc"),
            "--release-rect", f"{x0:g},{x1:g},{y0:g},{y1:g}", "--rel-th", f"{REL_TH:g}", "--mu", f"{mu:g}",
            "--xi", f"{xi:g}", "--tend", "300", "--out", str(out)]
    t0 = time.perf_counter()
    r = subprocess.run(args, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"avaframe_case.py failed ({r.returncode}):\n{r.stderr[-3000:]}")
    return wall, _json_line(r.stdout)


def run_engine(scenario: Path, out: Path, threads: int | None) -> tuple[float, dict]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    args = [sys.executable, "-m", "engine.cli", "run", str(scenario), "--out", str(out), "--overwrite", "--quiet"]
    t0 = time.perf_counter()
    r = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"engine run failed ({r.returncode}):\n{r.stderr[-3000:]}")
    s = json.loads((out / "summary.json").read_text())
    return wall, s


def _previous(path: Path, mu: float, xi: float) -> dict:
    try:
        old = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        raise SystemExit(f"--skip-avaframe: no readable results in {path}") from None
    for c in old.get("cases", []):
        if c["mu"] == mu and c["xi"] == xi and c.get("avaframe"):
            return c["avaframe"] | {"reused_from": str(path)}
    raise SystemExit(f"--skip-avaframe: {path} has no AvaFrame figures for mu {mu:g}, xi {xi:g}")


def bench_case(a, py, case: Path, work: Path, mu: float, xi: float) -> dict:
    scenario = engine_scenario(case, mu, xi, a.fidelity, a.threads, a.engine_args)
    ava_walls, eng_walls, ava_res, eng_res = [], [], None, None
    ava_load, eng_load = [], []
    for i in range(a.repeat):
        if py is not None:
            ava_load.append(os.getloadavg()[0])
            w, ava_res = run_avaframe(py, a.peers, case, work / f"ava_{mu:g}_{xi:g}", mu, xi)
            ava_walls.append(w)
            print(f"  avaframe mu {mu:g} xi {xi:g} run {i + 1}: {w:.2f} s, runout {ava_res['runout_m']} m",
                  file=sys.stderr)
        eng_load.append(os.getloadavg()[0])
        w, eng_res = run_engine(scenario, work / f"engine_{mu:g}_{xi:g}", a.threads)
        eng_walls.append(w)
        print(f"  engine   mu {mu:g} xi {xi:g} run {i + 1}: {w:.2f} s, {eng_res['n_steps']} steps",
              file=sys.stderr)
    eng_runout = runout_of_raster(work / f"engine_{mu:g}_{xi:g}" / "max_depth.tif")
    engine = {
        "runout_m": round(eng_runout, 2),
        "wall_s": statistics.median(eng_walls), "wall_s_runs": eng_walls,
        "load_avg_1m_runs": eng_load,
        "fidelity": a.fidelity, "engine_args": a.engine_args,
        "n_particles": eng_res["n_particles"], "n_steps": eng_res["n_steps"],
        "n_rhs_evaluations": eng_res["n_rhs_evaluations"], "sim_time_s": eng_res["sim_time_s"],
        "stopped_at_s": eng_res["stopped_at_s"], "in_process_wall_s_last_run": eng_res["wall_s"],
        "spacing_m": eng_res["spacing_m"], "integrator": eng_res["model"]["integrator"],
        "summary_runout_m": eng_res["runout_m"],
        "summary_runout_note": "the summary's own runout, from the downslope edge of the release",
    }
    if py is not None:
        avaf = {
            "runout_m": ava_res["runout_m"], "wall_s": statistics.median(ava_walls), "wall_s_runs": ava_walls,
            "load_avg_1m_runs": ava_load,
            "n_particles": ava_res["n_particles"], "n_steps": ava_res["n_iter"], "t_stop_s": ava_res["t_stop_s"],
            "dt_s": ava_res["dt"], "solver_wall_s": ava_res["solver_wall_s"], "dfa_cpu_s": ava_res["dfa_cpu_s"],
            "max_depth_m": ava_res["max_depth_m"], "max_velocity_ms": ava_res["max_velocity_ms"],
            "max_rss_mb": ava_res["max_rss_mb"], "version": ava_res["avaframe_version"],
        }
    else:
        avaf = _previous(Path(a.out), mu, xi)
    return {
        "mu": mu, "xi": xi, "repeat": a.repeat,
        "avaframe": avaf, "engine": engine,
        "speedup_avaframe_over_engine": avaf["wall_s"] / engine["wall_s"],
        "runout_diff_pct": 100.0 * (engine["runout_m"] - avaf["runout_m"]) / avaf["runout_m"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mu", type=float, default=0.2)
    ap.add_argument("--xi", type=float, default=1000.0, help="Voellmy xi (m/s2)")
    ap.add_argument("--case2", action="store_true", help=f"also run mu {CASE2[0]:g}, xi {CASE2[1]:g}")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fidelity", choices=["screening", "standard", "high"], default="standard")
    ap.add_argument("--engine-args", nargs="*", default=[], metavar="KEY=VALUE",
                    help="scenario overrides for this engine, e.g. numerics.cfl=0.2")
    ap.add_argument("--threads", type=int, default=None, help="Numba threads of this engine (default: all cores)")
    ap.add_argument("--skip-avaframe", action="store_true", help="reuse AvaFrame's figures from --out")
    ap.add_argument("--venv", type=Path, default=default_venv())
    ap.add_argument("--peers", type=Path, default=ROOT.parent / "shared" / "peers")
    ap.add_argument("--work", type=Path, default=None, help="keep the case and outputs here (default: temporary)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "vs_avaframe.json"))
    a = ap.parse_args(argv)
    a.peers = a.peers.resolve()
    if not (a.peers / "avaframe_case.py").is_file():
        raise SystemExit(f"--peers: no avaframe_case.py in {a.peers}")
    py = None if a.skip_avaframe else ensure_avaframe(a.venv)

    with tempfile.TemporaryDirectory(prefix="vs_avaframe_") as tmp:
        work = a.work.resolve() if a.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        case = make_case(a.peers, work)
        cases = [(a.mu, a.xi)] + ([CASE2] if a.case2 and (a.mu, a.xi) != CASE2 else [])
        rows = [bench_case(a, py, case, work, mu, xi) for mu, xi in cases]

    sys.path.insert(0, str(ROOT))
    from benchmarks.bench_rhs import emit, machine

    threads = a.threads or os.cpu_count()
    res = {
        "machine": {**machine(), "threads": threads},
        "threads": {"engine": threads, "avaframe": 1},
        "case": "30 deg incline 1000 m, R 200 m transition, 1000 m flat, 400 m wide, 5 m cells; "
                "release x 50-150 m, y 160-240 m, 2 m normal to the bed; Voellmy; t_end 300 s",
        "timing": "whole-process wall time (perf_counter around subprocess.run), median of repeat runs, "
                  "AvaFrame and this engine alternating; load_avg_1m_runs: the machine's 1-minute load "
                  "before each run (others' work on a shared machine slows Numba's threads)",
        "runout_definition": "far edge of the farthest cell with peak flow thickness > 0.1 m minus the "
                             "upslope edge of the release (x = 50 m), horizontal",
        "cases": rows,
    }
    emit(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
