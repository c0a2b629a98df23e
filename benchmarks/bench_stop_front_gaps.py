"""The footprint's growth against the stop window, step by step (a benchmark, not a test).

    python benchmarks/bench_stop_front_gaps.py trace SCENE OUT.json T0 [section.key=value ...]
    python benchmarks/bench_stop_front_gaps.py replay OUT.json TRACE.json ... [--end T]

``trace``: one run of SCENE (a scenario file, or avaAlr as ``bench_stop_window.py`` builds
it) with the overrides given (``numerics.stop_ke_fraction=0``: to end_time), recording from
simulated time T0 on, at every step, (t, kinetic energy, its peak so far, v_tail = the speed
of the fastest 1 % of the volume, footprint cells). ``replay``: where ``energy_and_front``
(engine/solver.py, ``Observer._front_still``; the flow before a stop does not depend on the
rule) would stop each trace, with its window from the fastest 1 % alone (the rule merged for
issue 18) and with FRONT_GAPS = 2, 3, 4 times the longest gap between footprint growths
counted at every step from FRONT_WATCH x the energy threshold on (gaps from the last one
before the energy gate on; and, ``all_gaps``, every gap since the watch began).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.bench_rhs import emit, machine  # noqa: E402

PEERS = ROOT.parent / "shared" / "peers" / "data"


def trace(scene: str, out: str, t0: float, overrides: list[str]) -> dict:
    import numba

    from engine import api, solver
    from engine.config import load_scenario

    if scene.endswith(".toml"):
        path = Path(scene)
    else:
        from benchmarks.bench_real_paths import engine_scenario
        path = engine_scenario(PEERS / scene / "Inputs", scene, "standard", [], Path(out).resolve().parent)
    scn = load_scenario(path)
    for kv in overrides:
        key, _, val = kv.partition("=")
        sec, name = key.split(".")
        obj = getattr(scn, sec)
        setattr(obj, name, type(getattr(obj, name))(float(val)))
    rows: list = []
    orig = solver.Observer.__call__

    def call(self, P, rhs, t, n):
        r = orig(self, P, rhs, t, n)
        if t >= t0 and self.footprint is not None:
            rows.append((t, self.ke, self.peak_ke, solver.tail_speed(rhs.speed, P.vol, P.active),
                         int(self.footprint())))
        return r

    solver.Observer.__call__ = call
    w = time.perf_counter()
    scene_, rec, res, choice = api.simulate_scenario(scn, path.parent)
    s = api.summary_of(scn, scene_, rec, res, choice)
    d = {"scene": Path(scene).stem, "overrides": overrides, "runout_m": s["runout_m"], "cell_m": float(rec.ter.dx),
         "output_interval": scn.scenario.output_interval, "end_time": scn.scenario.end_time,
         "stop_ke_fraction": 0.01, "wall_s": time.perf_counter() - w, "threads": numba.get_num_threads(),
         "machine": machine(), "rows": rows}
    Path(out).write_text(json.dumps(d))
    return d


def stop(d: dict, k: float, end: float, watch: float = 10.0, all_gaps: bool = False):
    """(t, footprint, why) where the rule with FRONT_GAPS = k stops trace d (k = 0: the
    fastest 1 % alone)."""
    cell, dt_out, frac = d["cell_m"], d["output_interval"], d["stop_ke_fraction"]
    next_out, grew, n_foot, gate, i_watch = 0.0, [], -1, None, None
    for t, ke, peak, v, n in d["rows"]:
        if t > end:
            break
        if t >= next_out - 1e-9 and n > n_foot:
            grew.append(t)
            n_foot = n
        if t >= next_out - 1e-9:
            next_out += dt_out
        if ke < watch * frac * peak and t > 2 * dt_out:
            i_watch = len(grew) if i_watch is None else i_watch
            if n > n_foot:
                grew.append(t)
                n_foot = n
        if ke < frac * peak and t > 2 * dt_out:
            gate = len(grew) if gate is None else gate
            if v * (end - t) < cell:
                return t, n, "tail under a cell before end_time"
            lo = i_watch + 1 if all_gaps else max(i_watch + 1, gate - 1)
            gaps = [grew[i] - grew[i - 1] for i in range(lo, len(grew))]
            w = max(cell / v if v > 0 else 0.0, k * max(gaps, default=0.0))
            if t - grew[-1] >= w:
                return t, n, f"window {w:.3g} s"
    return d["rows"][-1][0], d["rows"][-1][4], "end of trace"


def replay(out: str, traces: list[str], end: float | None) -> dict:
    runs = []
    for f in traces:
        d = json.loads(Path(f).read_text())
        e = end or d["end_time"]
        r = {"scene": d["scene"], "trace": Path(f).name, "end_time": e, "final_t": d["rows"][-1][0],
             "final_footprint": d["rows"][-1][4], "stops": []}
        for k, a in ((0.0, False), (2.0, False), (3.0, False), (4.0, False), (4.0, True)):
            t, n, why = stop(d, k, e, all_gaps=a)
            r["stops"].append({"front_gaps": k, "all_gaps": a, "t": t, "footprint": n,
                               "footprint_vs_final": n / r["final_footprint"] - 1, "why": why})
        runs.append(r)
    res = {"what": __doc__.strip().splitlines()[0], "machine": machine(), "runs": runs}
    emit(res, out)
    return res


if __name__ == "__main__":
    a = sys.argv[1:]
    if a[0] == "trace":
        trace(a[1], a[2], float(a[3]), a[4:])
    else:
        end = float(a[a.index("--end") + 1]) if "--end" in a else None
        files = [x for i, x in enumerate(a[2:]) if x != "--end" and (i == 0 or a[2:][i - 1] != "--end")]
        replay(a[1], files, end)
