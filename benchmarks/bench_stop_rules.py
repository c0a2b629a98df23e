"""Stop rules and time-step rules measured on the shipped scenes (a benchmark, not a test).

    python benchmarks/bench_stop_rules.py [--scenes ...] [--fidelity standard] [--out benchmarks/results/stop_rules.json]

Each scene runs under every combination of ``numerics.stop_rule`` (``energy``: kinetic
energy below ``stop_ke_fraction`` of its peak alone, as AvaFrame; ``energy_and_moving``:
also less than 1 % of the volume faster than 0.1 m/s) and ``numerics.time_step``
(``thesis``, eq. 4.76; ``lagrangian``), plus a reference with the thesis rule at CFL 0.05
(``--reference``). Recorded per run: runout, the peak fields (largest max depth and max
speed, and the L1 change of the max-depth raster against the first combination over the
union of the footprints), simulated and stopping time, steps, evaluations and warm wall time
(one warm-up run first, so compilation is excluded), with the machine and thread count.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SCENES = ["incline_voellmy", "yu_tung_road_like", "trondheim_flume_none", "trondheim_flume_plate",
          "trondheim_flume_rack", "dam_break_1d", "dam_break_two_phase_low_permeability"]
COMBOS = [("energy_and_moving", "thesis"), ("energy", "thesis"), ("energy_and_moving", "lagrangian"),
          ("energy", "lagrangian")]


def run_one(name: str, fidelity: str, stop_rule: str, time_step: str, cfl: float | None = None) -> dict:
    from engine import api
    from engine.config import load_scenario

    scn = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    scn.numerics.fidelity = fidelity
    scn.numerics.stop_rule = stop_rule
    scn.numerics.time_step = time_step
    if cfl is not None:
        scn.numerics.cfl = cfl
    t0 = time.perf_counter()
    scene, rec, res, choice = api.simulate_scenario(scn, ROOT / "scenarios")
    wall = time.perf_counter() - t0
    s = api.summary_of(scn, scene, rec, res, choice)
    return {"scene": name, "fidelity": fidelity, "stop_rule": stop_rule, "time_step": time_step,
            "cfl": s["numerics"]["cfl"], "runout_m": s["runout_m"], "max_depth_m": s["max_depth_m"],
            "max_speed_ms": s["max_speed_ms"], "sim_time_s": s["sim_time_s"], "stop_reason": s["stop_reason"],
            "n_steps": s["n_steps"], "n_rhs_evaluations": s["n_rhs_evaluations"], "n_particles": s["n_particles"],
            "wall_s": wall, "_max_depth": rec.max_depth}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", nargs="+", default=SCENES)
    ap.add_argument("--fidelity", default="standard")
    ap.add_argument("--reference", action="store_true", help="also run the thesis rule at CFL 0.05")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    import numba

    from benchmarks.bench_rhs import emit, machine

    if a.threads:
        numba.set_num_threads(a.threads)
    run_one("dam_break_1d", "screening", "energy", "thesis")  # warm-up: compile outside the timings
    out = {"machine": {**machine(), "threads": numba.get_num_threads()}, "runs": []}
    for name in a.scenes:
        combos = list(COMBOS) + ([("energy_and_moving", "thesis", 0.05)] if a.reference else [])
        base = None
        for c in combos:
            r = run_one(name, a.fidelity, c[0], c[1], c[2] if len(c) > 2 else None)
            md = r.pop("_max_depth")
            if base is None:
                base = (r, md)
            b, bmd = base
            foot = (md > 0.01) | (bmd > 0.01)
            r["runout_change_vs_first"] = (r["runout_m"] - b["runout_m"]) / b["runout_m"] if b["runout_m"] else None
            r["max_depth_raster_l1_change"] = float(np.abs(md - bmd)[foot].sum() / max(bmd[foot].sum(), 1e-300))
            out["runs"].append(r)
            print(json.dumps(r), file=sys.stderr, flush=True)
    emit(out, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
