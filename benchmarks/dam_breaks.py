"""The thesis's dam breaks (thesis 5.2, Figures 5-5 and 5-6) at the shipped scenario settings.

    PYTHONPATH=$PWD python3 benchmarks/dam_breaks.py

Runs every ``scenarios/dam_break_*.toml`` and writes ``benchmarks/results/dam_breaks.json``
(the fronts from x = 0 at 2 s, their advance over the last 0.5 s, the mean p_rel, the machine and
the thread count) and prints the rows of docs/model.md section 11.1. About 30 s of CPU after
compilation. ``measure`` is what a validation table can call.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numba

from engine.api import simulate_scenario
from engine.config import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"
# thesis 5.2 (fronts at 2 s from the channel's upstream end)
THESIS = {"dam_break_one_phase_granular": "28 m",
          "dam_break_two_phase_low_permeability": "solid 31 m, fronts coincide",
          "dam_break_two_phase_high_permeability": "solid 36 m, the solid stops, the water runs on",
          "dam_break_two_phase_low_permeability_pore_pressure": "a notable change (Figure 5-6)",
          "dam_break_two_phase_high_permeability_pore_pressure": "no considerable change (Figure 5-6)",
          "dam_break_one_phase_high_consolidation": "coincides with the high-permeability solid (Figure 5-6)",
          "dam_break_1d": "-"}


def _at(rows, key, t):
    return next(r[key] for r in rows if abs(r["t"] - t) < 1e-6)


def measure(name: str) -> dict:
    """Fronts (m from x = 0) at the end time and their advance over its last 0.5 s."""
    scn = load_scenario(SCEN / f"{name}.toml")
    t0 = time.perf_counter()
    _, rec, res, choice = simulate_scenario(scn)
    last = rec.rows[-1]
    t_end = last["t"]
    out = {"file": name, "phases": choice["phases"], "t_end_s": t_end, "wall_s": time.perf_counter() - t0,
           "threads": res.threads, "thesis": THESIS.get(name, "")}
    keys = ("solid_front_distance", "fluid_front_distance") if "solid_front_distance" in last else ("front_distance",)
    for k in keys:
        out[k] = last[k]
        out[k + "_last_0.5s"] = last[k] - _at(rec.rows, k, t_end - 0.5)
    if "mean_p_rel" in last:
        out["mean_p_rel"] = last["mean_p_rel"]
    return out


def main():
    rows = [measure(p.stem) for p in sorted(SCEN.glob("dam_break_*.toml"))]
    doc = {"machine": platform.platform(), "cpu_count": os.cpu_count(), "numba_threads": numba.get_num_threads(),
           "note": "wall times on a shared machine are indicative only", "runs": rows}
    dest = ROOT / "benchmarks" / "results" / "dam_breaks.json"
    dest.write_text(json.dumps(doc, indent=2) + "\n")
    for r in rows:
        if "solid_front_distance" in r:
            e = (f"{r['solid_front_distance']:.2f} / {r['fluid_front_distance']:.2f} m | "
                 f"{r['solid_front_distance_last_0.5s']:+.2f} / {r['fluid_front_distance_last_0.5s']:+.2f} m")
        else:
            e = f"{r['front_distance']:.2f} m | {r['front_distance_last_0.5s']:+.2f} m"
        print(f"| {r['file']} | {r['thesis']} | {e} |")
    print(f"wrote {dest.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
