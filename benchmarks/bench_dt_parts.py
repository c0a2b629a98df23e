"""Which part of Yu Tung-like makes its runout depend on the time step (issue 18 item 2; a
benchmark, not a test).

    python benchmarks/bench_dt_parts.py VARIANT [--cfl 0.25 0.125 0.0625] [--end 40] [--fidelity screening]

VARIANT switches parts of scenarios/yu_tung_road_like.toml off, joined by ``+``: ``base`` (as
shipped), ``noero`` (no entrainment), ``nopore`` (no pore pressure), ``coulomb`` (a frictional
solid, phi 40 deg, instead of Perzyna), ``onephase`` (the mixture as one phase), ``nodrag``
(two phases, the interaction drag sub-step not applied). Each run goes to a fixed ``--end``
(no stop rule: ``stop_ke_fraction = 0``, so the stop rule's timing does not enter), the thesis
time step, one thread, no products; printed per CFL: nodes, steps, runout and footprint (as
bench_convergence.py measures them) at the end and the runout every 5 s.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import benchmarks.bench_convergence as bc  # noqa: E402 - after the sys.path insert


def scenario_for(variant: str, fidelity: str):
    from engine import substeps
    from engine.config import load_scenario

    def scen(name, data, end_time=None, **numerics):
        with open(ROOT / "scenarios" / "yu_tung_road_like.toml", "rb") as f:
            raw = tomllib.load(f)
        m = raw["model"]
        for v in variant.split("+"):
            if v == "noero":
                m.pop("erosion")
            elif v == "nopore":
                m["pore_pressure"] = {"model": "none"}
            elif v == "coulomb":
                m["rheology"] = {"law": "frictional", "phi_deg": 40.0}
            elif v == "onephase":
                m["phases"] = 1
                m.pop("fluid_rheology")
                m.pop("interaction")
            elif v == "nodrag":
                substeps.Drag.__call__ = lambda self, P, rhs0, inc, dt: None
            elif v != "base":
                raise SystemExit(f"unknown variant part {v!r}")
        raw["numerics"]["fidelity"] = fidelity
        scn = load_scenario(raw)
        scn.report.snapshots = False
        scn.report.quicklook = False
        scn.numerics.threads = 1
        if end_time is not None:
            scn.scenario.end_time = end_time
        for k, val in numerics.items():
            setattr(scn.numerics, k, val)
        return scn, ROOT / "scenarios"

    return scen


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("variant")
    ap.add_argument("--cfl", nargs="+", type=float, default=[0.25, 0.125, 0.0625])
    ap.add_argument("--end", type=float, default=40.0)
    ap.add_argument("--fidelity", default="screening")
    a = ap.parse_args(argv)
    import numba

    numba.set_num_threads(1)
    bc.scenario = scenario_for(a.variant, a.fidelity)
    for c in a.cfl:
        r = bc.run("yu_tung_road_like", ROOT.parent / "shared", a.end, time_step="thesis", cfl=c,
                   stop_ke_fraction=0.0)
        tr = {round(o["t"]): o["runout_m"] for o in r["trace"]}
        print(a.variant, a.fidelity, c, r["n_particles"], r["steps"], round(r["sim_time_s"], 2),
              round(r["runout_m"], 1), r["footprint_m2"], round(r["max_speed_ms"], 2),
              [(k, round(tr[k], 1)) for k in sorted(tr) if k % 5 == 0], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
