"""Wall time and work of the shipped scenes at each fidelity preset (a benchmark, not a test).

    python benchmarks/bench_scenes.py [--scenes incline_voellmy ...] [--fidelity screening standard]
        [--timeout-per-run 300] [--threads N] [--cold] [--merge] [--out benchmarks/results/scenes.json]

Scenes (default): ``incline_voellmy``, ``yu_tung_road_like``, ``trondheim_flume_rack``,
``dam_break_two_phase_low_permeability`` from ``scenarios/``; presets (default): screening,
standard, high. Each (scene, preset) runs in its own fresh process, under a limit of
``--timeout-per-run`` seconds (a run over it is recorded as ``"status": "timeout"``):

  * warm-up: the same scene at screening for two output intervals (``first_call_s``: the
    first simulation of a fresh process, Numba's on-disk cache loaded or, with ``--cold`` and an
    empty cache, everything compiled; ``compiles_in_warmup`` counts the compilations);
  * then the run itself, in memory (``engine.api.simulate_scenario``, outputs recorded as for a
    real run, files not written), timed with ``time.perf_counter``: ``wall_s``; a compilation
    the warm-up missed is counted in ``compiles_in_run`` and its time in ``compile_s_in_run``.

Reported per run: wall_s, n_steps, n_rhs_evaluations, n_particles, runout_m (the scene's own
definition, ``report.runout_origin`` or the downslope edge of the release; per phase too for
two-phase scenes), stopped_at_s, the machine's load average around the run (others' work on
a shared machine stalls Numba's parallel loops), as JSON with the machine and thread count.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENES = ["incline_voellmy", "yu_tung_road_like", "trondheim_flume_rack", "dam_break_two_phase_low_permeability"]
FIDELITIES = ["screening", "standard", "high"]


class _JitTimer:
    """Numba compilations (outermost ones only: they nest) and their seconds."""

    def __init__(self):
        from numba.core import event

        class L(event.Listener):
            def on_start(s, e):
                if s.depth == 0:
                    s.t0 = time.perf_counter()
                s.depth += 1

            def on_end(s, e):
                s.depth -= 1
                if s.depth == 0:
                    s.n += 1
                    s.seconds += time.perf_counter() - s.t0

        self.listener = L()
        self.listener.depth, self.listener.n, self.listener.seconds = 0, 0, 0.0
        self._cm = event.install_listener("numba:compile", self.listener)

    def __enter__(self):
        self._cm.__enter__()
        return self.listener

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)


def child(scene: str, fidelity: str) -> dict:
    """One (scene, preset) in this process: warm-up, then the timed run."""
    from engine.api import simulate_scenario, summary_of
    from engine.config import load_scenario

    path = ROOT / "scenarios" / f"{scene}.toml"
    warm = load_scenario(path)
    warm.numerics.fidelity = "screening"
    warm.scenario.end_time = min(warm.scenario.end_time, 2.0 * warm.scenario.output_interval)
    with _JitTimer() as jit_warm:
        t0 = time.perf_counter()
        simulate_scenario(warm, path.parent)
        first = time.perf_counter() - t0

    scn = load_scenario(path)
    scn.numerics.fidelity = fidelity
    with _JitTimer() as jit:
        t0 = time.perf_counter()
        scene_, rec, res, choice = simulate_scenario(scn, path.parent)
        wall = time.perf_counter() - t0
    s = summary_of(scn, scene_, rec, res, choice)
    import numba

    row = {"scene": scene, "fidelity": fidelity, "status": "ok", "wall_s": wall, "first_call_s": first,
           "compiles_in_warmup": jit_warm.n, "compiles_in_run": jit.n, "compile_s_in_run": jit.seconds,
           "n_steps": s["n_steps"], "n_rhs_evaluations": s["n_rhs_evaluations"],
           "n_particles": s["n_particles"], "spacing_m": s["spacing_m"], "runout_m": s["runout_m"],
           "stopped_at_s": s["stopped_at_s"], "sim_time_s": s["sim_time_s"], "end_time_s": scn.scenario.end_time,
           "phases": s["model"]["phases"], "pore_pressure": s["model"]["pore_pressure"],
           "mass_balance_error": s["mass_balance_error"], "threads": numba.get_num_threads()}
    if "phases" in s:
        row["runout_m_per_phase"] = {k: v["runout_m"] for k, v in s["phases"].items()}
    return row


def run_one(scene: str, fidelity: str, timeout: float, threads: int | None, cold: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    args = [sys.executable, str(Path(__file__).resolve()), "--child", scene, fidelity]
    with tempfile.TemporaryDirectory(prefix="numba_cold_") as cache:
        if cold:
            env["NUMBA_CACHE_DIR"] = cache
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        try:
            r = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"scene": scene, "fidelity": fidelity, "status": "timeout", "limit_s": timeout,
                    "load_avg_1m_before": load, "load_avg_1m_after": os.getloadavg()[0]}
        process = time.perf_counter() - t0
    if r.returncode != 0:
        return {"scene": scene, "fidelity": fidelity, "status": "error", "rc": r.returncode,
                "stderr": r.stderr[-2000:]}
    row = json.loads(r.stdout.strip().splitlines()[-1])
    row["process_wall_s"] = process
    row["load_avg_1m_before"] = load
    row["load_avg_1m_after"] = os.getloadavg()[0]
    row["numba_cache"] = "empty (cold)" if cold else "as found"
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=SCENES, help="scenario names (scenarios/<name>.toml)")
    ap.add_argument("--fidelity", nargs="+", choices=FIDELITIES, default=FIDELITIES)
    ap.add_argument("--timeout-per-run", type=float, default=300.0, help="limit of one (scene, preset) (s)")
    ap.add_argument("--threads", type=int, default=None, help="Numba threads (default: all cores)")
    ap.add_argument("--cold", action="store_true", help="empty Numba cache for each run (first_call_s = compile)")
    ap.add_argument("--merge", action="store_true", help="keep the rows of --out that this call does not rerun")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "scenes.json"))
    ap.add_argument("--child", nargs=2, metavar=("SCENE", "FIDELITY"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        sys.path.insert(0, str(ROOT))
        print(json.dumps(child(*a.child)))
        return 0
    for s in a.scenes:
        if not (ROOT / "scenarios" / f"{s}.toml").is_file():
            raise SystemExit(f"--scenes: no scenarios/{s}.toml")

    rows = []
    for scene in a.scenes:
        for fid in a.fidelity:
            r = run_one(scene, fid, a.timeout_per_run, a.threads, a.cold)
            rows.append(r)
            brief = {k: r.get(k) for k in ("scene", "fidelity", "status", "wall_s", "n_steps", "n_particles",
                                           "runout_m")}
            print(json.dumps(brief), file=sys.stderr)
    out = Path(a.out)
    if a.merge and out.is_file():
        done = {(r["scene"], r["fidelity"]) for r in rows}
        old = [r for r in json.loads(out.read_text()).get("results", []) if (r["scene"], r["fidelity"]) not in done]
        order = {(s, f): i for i, (s, f) in enumerate((s, f) for s in SCENES for f in FIDELITIES)}
        rows = sorted(old + rows, key=lambda r: order.get((r["scene"], r["fidelity"]), len(order)))

    sys.path.insert(0, str(ROOT))
    from benchmarks.bench_rhs import emit, machine

    res = {"machine": {**machine(), "threads": a.threads or os.cpu_count()},
           "timing": "in-process simulate_scenario after a warm-up in the same fresh process; "
                     "one process per (scene, preset); load_avg_1m_* is the machine's 1-minute load "
                     "around each run (other work on a shared machine slows Numba's threads a lot)",
           "timeout_per_run_s": a.timeout_per_run, "results": rows}
    emit(res, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
