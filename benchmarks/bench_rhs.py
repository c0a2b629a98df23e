"""Right-hand-side and neighbour-search throughput (a benchmark, not a test).

    python benchmarks/bench_rhs.py [--out benchmarks/results/rhs.json] [--sizes 10000 100000]

For each particle count (2D, a jittered lattice on a 30 deg plane; one evaluation of the
model of ``engine/rhs.py`` = one full right-hand side: neighbour-list check, wall ghosts,
Shepard depth, terrain + friction, pressure forces) and thread count, reports
  * rhs_particle_evals_per_s = N * evaluations / s with the Verlet list kept (warm),
  * rhs_particle_evals_per_s_rebuilding = the same with the list rebuilt every evaluation,
  * heun_step_particle_evals_per_s = a Heun step (one rebuild for its two evaluations),
  * rhs_particle_evals_per_s_shuffled = kept list, the nodes in a random memory order
                               (the order that sorting by cell at each rebuild undoes),
  * neighbour_list_build_s   = one rebuild of the Verlet list (cell list + count + fill),
  * peak_rss_mb              = peak resident memory of the process so far,
  * cold_first_call_s        = first evaluation in a fresh process with an empty Numba
                               cache (compilation included), measured in a subprocess,
and prints JSON with the machine (CPU model, cores) and the thread count.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict:
    """The machine a benchmark ran on (CPU model, cores, Python, Numba and its thread cap), the
    threading settings given in the environment and the 1-minute load average at the call."""
    import numba

    env = {k: os.environ[k] for k in ("NUMBA_THREADING_LAYER", "OMP_WAIT_POLICY", "OMP_NUM_THREADS")
           if k in os.environ}
    return {"cpu": _cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
            "numba": numba.__version__, "numba_max_threads": numba.config.NUMBA_NUM_THREADS,
            "threading_env": env, "load_avg_1m": os.getloadavg()[0]}


def emit(res: dict, out: str | Path | None) -> None:
    """Print a benchmark's JSON and write it to ``out`` (its folder made) when given."""
    txt = json.dumps(res, indent=2)
    print(txt)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(txt + "\n")


def setup(n: int):
    from engine import api
    from engine.config import load_scenario
    from engine.scene import build_scene

    side = float(np.sqrt(n))  # spacing 1 m
    scn = load_scenario({
        "scenario": {"end_time": 1.0, "dimension": 2},
        "terrain": {"kind": "plane", "slope_deg": 30.0, "length": side + 40, "width": side + 40, "cell": 2.0},
        "release": {"box": {"x": [20.0, 20.0 + side], "y": [-side / 2, side / 2], "thickness": 1.0},
                    "solid_fraction": 1.0},
        "model": {"rheology": {"law": "voellmy", "mu": 0.2, "xi": 500.0}, "pore_pressure": {"model": "none"}},
        "numerics": {"spacing": 1.0},
    })
    scene = build_scene(scn, None)
    phys, num, P, _ = api.prepare(scn, scene)
    rng = np.random.default_rng(0)
    P.x = P.x + rng.uniform(-0.2, 0.2, P.x.shape)
    P.v = rng.normal(0, 1.0, P.v.shape)
    return scene, phys, num, P


def _model(scene, phys, num, P):
    from engine.rhs import model_for

    m = model_for(P, scene.terrain, scene.walls, phys, num)
    m.prepare(P, 2)
    return m


def measure(n: int, threads: int, reps: int) -> dict:
    import numba

    numba.set_num_threads(threads)
    scene, phys, num, P = setup(n)
    t0 = time.perf_counter()
    m = _model(scene, phys, num, P)
    out = m.stages[0]
    m.evaluate(P, P.x, P.v, out)
    first = time.perf_counter() - t0
    # kept list: the evaluations of a Runge-Kutta step between rebuilds
    t0 = time.perf_counter()
    for _ in range(reps):
        m.evaluate(P, P.x, P.v, out)
    dt = (time.perf_counter() - t0) / reps
    # the list rebuilt at every evaluation (the worst case: a node moved past the skin each time)
    t0 = time.perf_counter()
    for _ in range(reps):
        m.nl.n = -1
        m.evaluate(P, P.x, P.v, out)
    dtb = (time.perf_counter() - t0) / reps
    nl = m.nl
    listed = float(nl.n_pairs) / P.n
    in_support = float(m.scratch.cnt.sum()) / P.n
    t0 = time.perf_counter()
    for _ in range(reps):
        nl.rebuild(P.x, P.v, P.hsm, P.active)
    dtn = (time.perf_counter() - t0) / reps
    # the same nodes in a random order (what sorting by cell at each rebuild undoes)
    q = np.random.default_rng(1).permutation(P.n)
    for name in P.FIELDS:
        if getattr(P, name) is not None:
            setattr(P, name, np.ascontiguousarray(getattr(P, name)[q]))
    ms = _model(scene, phys, num, P)
    ms.evaluate(P, P.x, P.v, ms.stages[0])
    t0 = time.perf_counter()
    for _ in range(reps):
        ms.evaluate(P, P.x, P.v, ms.stages[0])
    dts = (time.perf_counter() - t0) / reps
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"n_particles": int(P.n), "threads": threads, "rhs_s": dt, "rhs_rebuild_s": dtb,
            "rhs_particle_evals_per_s": P.n / dt,
            "rhs_particle_evals_per_s_per_thread": P.n / dt / threads,
            "rhs_particle_evals_per_s_rebuilding": P.n / dtb,
            "rhs_particle_evals_per_s_shuffled": P.n / dts,
            "heun_step_particle_evals_per_s": 2 * P.n / (dt + dtb),
            "mean_neighbours": in_support, "mean_listed": listed,
            "neighbour_list_build_s": dtn, "neighbour_pairs_listed_per_s": listed * P.n / dtn,
            "first_call_in_process_s": first, "peak_rss_mb": peak}


def cold(n: int, threads: int) -> float:
    """First evaluation in a fresh interpreter with an empty Numba cache."""
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d, NUMBA_NUM_THREADS=str(max(threads, 1)))
        root = str(Path(__file__).resolve().parent.parent)
        code = (f"import time,sys; sys.path.insert(0, {root!r}); t=time.perf_counter();"
                "from benchmarks.bench_rhs import setup, _model;"
                f"s,ph,nu,P=setup({n}); m=_model(s,ph,nu,P); m.evaluate(P,P.x,P.v,m.stages[0]);"
                "print(time.perf_counter()-t)")
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        return float(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--no-cold", action="store_true")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    import numba

    res = {"machine": machine(), "results": []}
    for n in a.sizes:
        for th in a.threads:
            if th > numba.config.NUMBA_NUM_THREADS:
                continue
            r = measure(n, th, a.reps if n <= 20_000 else max(2, a.reps // 4))
            if not a.no_cold and n <= 100_000:
                r["cold_first_call_s"] = cold(n, th)
            res["results"].append(r)
            print(json.dumps(r), file=sys.stderr)
    emit(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
