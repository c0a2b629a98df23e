"""The stop rule's window, measured against a run to a long end_time (a benchmark, not a test).

    python benchmarks/bench_stop_window.py run SCENE OUT.json [section.key=value ...]
    python benchmarks/bench_stop_window.py table OUT.json RUN.json ... [--note TEXT]

``run``: one run of SCENE (a scenario file, or avaAlr / avaWog built from
``../shared/peers/data`` as ``bench_real_paths.py`` builds them: fidelity standard, output
interval 5 s, end_time 400 s) with the overrides given (``scenario.end_time=400``,
``numerics.stop_ke_fraction=0`` for the long run), and its runout (summary.json's
``runout_m``), simulated time, steps, stop reason and footprint (cells whose peak depth
exceeded ``report.front_threshold``), with the machine, the thread count and the load.
``table``: the runs merged, each run against the long run of its scene at the same output
interval (runout and footprint relative change; the output times cap the step, so runs at
different output intervals are different flows).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.bench_rhs import emit, machine  # noqa: E402

PEERS = ROOT.parent / "shared" / "peers" / "data"


def apply_overrides(scn, overrides: list[str]) -> None:
    """Set ``SECTION.KEY=VALUE`` overrides on a loaded scenario (numbers cast to the field's type)."""
    for kv in overrides:
        key, _, val = kv.partition("=")
        sec, name = key.split(".")
        obj = getattr(scn, sec)
        cur = getattr(obj, name)
        setattr(obj, name, val if isinstance(cur, str) else type(cur)(float(val)) if cur is not None else float(val))


def run(scene: str, out: str, overrides: list[str]) -> dict:
    import numba

    from engine import api
    from engine.config import load_scenario

    if scene.endswith(".toml"):
        path = Path(scene)
    else:
        from benchmarks.bench_real_paths import engine_scenario
        work = Path(out).resolve().parent
        path = engine_scenario(PEERS / scene / "Inputs", scene, "standard", [], work)
    scn = load_scenario(path)
    apply_overrides(scn, overrides)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    scene_, rec, res, choice = api.simulate_scenario(scn, path.parent)
    wall = time.perf_counter() - t0
    s = api.summary_of(scn, scene_, rec, res, choice)
    d = {"scene": Path(scene).stem, "overrides": overrides, "stop_rule": scn.numerics.stop_rule,
         "output_interval": scn.scenario.output_interval, "end_time": scn.scenario.end_time,
         **{k: s[k] for k in ("runout_m", "sim_time_s", "stop_reason", "n_steps", "n_particles")},
         "footprint_cells": rec.footprint_cells(), "cell_m": float(rec.ter.dx), "front_threshold_m": rec.threshold,
         "wall_s": wall, "threads": numba.get_num_threads(), "load_avg_1m_start": load0, "machine": machine()}
    emit(d, out)
    return d


def table(out: str, runs: list[str], note: str) -> dict:
    rs = [json.loads(Path(r).read_text()) for r in runs]
    for r in rs:
        r["scene"] = Path(r["scene"]).stem
    longs = {(r["scene"], r["output_interval"]): r for r in rs if "numerics.stop_ke_fraction=0" in r["overrides"]}
    rows = []
    for r in rs:
        ref = longs.get((r["scene"], r["output_interval"]))
        if ref is not None and r is not ref:
            r = dict(r, runout_vs_long=r["runout_m"] / ref["runout_m"] - 1,
                     footprint_vs_long=r["footprint_cells"] / ref["footprint_cells"] - 1)
        rows.append(r)
    res = {"what": __doc__.strip().splitlines()[0], "note": note, "machine": machine(), "runs": rows}
    emit(res, out)
    return res


if __name__ == "__main__":
    a = sys.argv[1:]
    if a[0] == "run":
        run(a[1], a[2], a[3:])
    else:
        note = a[a.index("--note") + 1] if "--note" in a else ""
        files = [x for x in a[2:] if x != "--note" and x != note]
        table(a[1], files, note)
