"""The stop rule's projection, measured against runs to a long end_time (a benchmark, not a test).

    python benchmarks/bench_stop_projection.py trace SCENE OUT.json [section.key=value ...]
    python benchmarks/bench_stop_projection.py run SCENE OUT.json [section.key=value ...]
    python benchmarks/bench_stop_projection.py replay OUT.json TRACE.json ... [--end T]
    python benchmarks/bench_stop_projection.py table OUT.json REF.json RUN.json ...

SCENE: a scenario file, or avaAlr / avaWog built from ``../shared/peers/data`` as
``bench_real_paths.py`` builds them (fidelity standard, output interval 5 s, end_time 400 s),
always with ``report.snapshots`` and ``report.quicklook`` off (the products the stop rule needs
only: the peak rasters) and the overrides given.

``trace``: one run (``numerics.stop_ke_fraction=0``: to end_time) recording, at every step
from 10 x 1 % of the peak kinetic energy on (``FRONT_WATCH``), (t, step, kinetic energy, its
peak so far, v_tail = the speed of the fastest 1 % of the volume, the footprint's cell count,
the front's reach R = ``engine.solver.front_reach`` from the release's centroid and from the
runout's origin, ``Recorder.front_frame``) and, every
simulated second, the runout: along ``Inputs/LINES/path_aimec.shp`` as AIMEC measures it on
the real paths (``bench_convergence.Measure``: peak depth > 0.1 m within 50 m of the path),
summary.json's ``runout_m`` measure elsewhere (the straight-line distance from the runout
origin to the farthest cell over ``report.front_threshold``; the incline: its far edge).

``replay``: where each rule would stop each trace (the flow before a stop does not depend on
the rule): main's gap window (``bench_stop_front_gaps.stop``, FRONT_GAPS = 4) and the
projection (``engine.solver.front_projection``) as proposed and as adopted, with the adopted
rule's parts taken out one at a time (``VARIANTS``); the footprint and the runout there (at the first
second at or after the stop) against the trace's end.

``run``: one run under the scene's stop rule: stop reason, simulated time, steps, runout (as
``trace``) and footprint cells. ``table``: runs against a reference run (``trace`` or ``run``).
Machine, Numba threads and load are recorded.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.bench_rhs import emit, machine  # noqa: E402
from benchmarks.bench_stop_window import apply_overrides  # noqa: E402

PEERS = ROOT.parent / "shared" / "peers" / "data"
WATCH, FRAC = 10.0, 0.01


def _scenario(scene: str, out: str, overrides: list[str]):
    from engine.config import load_scenario

    if scene.endswith(".toml"):
        path = Path(scene)
    else:
        from benchmarks.bench_real_paths import engine_scenario
        path = engine_scenario(PEERS / scene / "Inputs", scene, "standard", [], Path(out).resolve().parent)
    scn = load_scenario(path)
    scn.report.snapshots = False
    scn.report.quicklook = False
    apply_overrides(scn, overrides)
    return scn, path


def _trace_run(scene, out, overrides):
    """As ``_simulate`` with the hook, the runout read every simulated second from the recorder
    (the Observer's ``on_output``) and the scene's terrain."""
    import numba

    from engine import api, solver

    scn, path = _scenario(scene, out, overrides)
    name = Path(scene).stem
    rows: list = []
    reach: list = []
    state: dict = {}
    orig = solver.Observer.__call__
    real = name in ("avaAlr", "avaWog")

    def runout_now(rec):
        rec.join()
        if real:
            if "m" not in state:
                from benchmarks.bench_convergence import Measure
                state["m"] = Measure(name, SimpleScene(rec), PEERS, rec.threshold)
            return state["m"](rec.max_depth)[0]
        wet = rec.max_depth > rec.threshold
        if not wet.any():
            return 0.0
        iy, ix = np.nonzero(wet)
        xs, ys = rec.ter.cell_centres()
        if name == "incline_voellmy":
            return float(xs[ix].max() + 0.5 * rec.ter.dx - 50.0)
        o = rec.origin
        if rec.generated or rec.dim == 1:
            return float((xs[ix] + 0.5 * rec.ter.dx).max() - o[0])
        return float(np.hypot(xs[ix] - o[0], ys[iy] - o[1]).max())

    def call(self, P, rhs, t, n):
        r = orig(self, P, rhs, t, n)
        if "c" not in state:
            w = np.where(P.active, P.vol, 0.0)
            state["c"] = (P.x * w[:, None]).sum(axis=0) / w.sum()
        if self.footprint is not None and self.peak_ke > 0 and self.ke < WATCH * FRAC * self.peak_ke:
            R = solver.front_reach(P.x, rhs.H, P.active, state["c"][0], state["c"][1], float(self.threshold))
            x0, y0, mode = self.on_output.front_frame()
            R0 = solver.front_reach(P.x, rhs.H, P.active, x0, y0, float(self.threshold), mode)
            rows.append((t, n, self.ke, self.peak_ke, solver.tail_speed(rhs.speed, P.vol, P.active),
                         int(self.footprint()), R, R0))
            if not reach or t >= reach[-1][0] + 1.0 or r is not None:
                reach.append((t, runout_now(self.on_output)))
        return r

    solver.Observer.__call__ = call
    w = time.perf_counter()
    load0 = os.getloadavg()[0]
    try:
        scene_, rec, res, choice = api.simulate_scenario(scn, path.parent)
    finally:
        solver.Observer.__call__ = orig
    wall = time.perf_counter() - w
    s = api.summary_of(scn, scene_, rec, res, choice)
    d = {"scene": name, "overrides": overrides, "stop_rule": scn.numerics.stop_rule,
         "output_interval": scn.scenario.output_interval, "end_time": scn.scenario.end_time,
         "runout_m": runout_now(rec), "runout_kind": "aimec" if real else "straight / incline edge",
         "summary_runout_m": s["runout_m"], "sim_time_s": s["sim_time_s"], "stop_reason": s["stop_reason"],
         "n_steps": s["n_steps"], "n_particles": s["n_particles"], "footprint_cells": rec.footprint_cells(),
         "cell_m": float(rec.ter.dx), "front_threshold_m": rec.threshold, "wall_s": wall,
         "threads": numba.get_num_threads(), "load_avg_1m_start": load0, "machine": machine()}
    return d, rows, reach, scene_, rec


class SimpleScene:
    """What ``bench_convergence.Measure`` reads of a scene: its terrain and origin."""

    def __init__(self, rec):
        self.terrain = rec.ter
        self.origin = rec.origin


def run(scene: str, out: str, overrides: list[str]) -> dict:
    d, rows, reach, _, _ = _trace_run(scene, out, overrides)
    emit(d, out)
    return d


def _projection_stop(d: dict, end: float, window: float = 0.125, origin: bool = True, count_bound: bool = True,
                     front_end: bool = True, reach_tol=0.005, area_tol=0.01):
    """(t, steps, footprint, why) where the projection stops trace d: R from the runout's origin
    (``origin``, else the release's centroid), the count's one cell per the time since its last
    growth (``count_bound``), the end-time clause on the front's rate as well as v_tail's
    (``front_end``)."""
    from collections import deque

    from engine.solver import front_projection

    cell, dt_out = d["cell_m"], d["output_interval"]
    col = 7 if origin else 6
    hist: deque = deque()
    n_last, t_grew = -1, None
    for row in d["rows"]:
        t, n, ke, peak, v, foot = row[:6]
        if t > end:
            break
        if foot > n_last:
            n_last, t_grew = foot, t
        hist.append((t, row[col], foot))
        start = t - window * t
        while len(hist) > 1 and hist[1][0] <= start:
            hist.popleft()
        if ke < FRAC * peak and t > 2 * dt_out:
            p = front_projection(hist, t, end, window, t_grew=t_grew if count_bound else None)
            if p is None and front_end:
                continue
            if max(v * (end - t), p[0] if (p is not None and front_end) else 0.0) < cell:
                return t, n, foot, "tail (and front) under a cell before end_time"
            if p is not None and p[0] <= reach_tol * hist[-1][1] and p[1] <= area_tol * hist[-1][2]:
                return t, n, foot, f"projection (dR {p[0]:.3g} m of R {hist[-1][1]:.4g} m, dn {p[1]:.3g} cells)"
    r = d["rows"][-1]
    return r[0], r[1], r[5], "end of trace"


VARIANTS = (("as proposed: R from the release's centroid, v_tail end clause, T_w = t/8",
             dict(window=0.125, origin=False, count_bound=False, front_end=False)),
            ("this rule: R from the runout origin, front-rate end clause, count bound, T_w = t/8", dict(window=0.125)),
            ("this rule, T_w = t/4", dict(window=0.25)),
            ("this rule, T_w = t/16", dict(window=1.0 / 16)),
            ("this rule, v_tail end clause only", dict(front_end=False)),
            ("this rule, no count bound", dict(count_bound=False)),
            ("this rule, R from the release's centroid", dict(origin=False)))


def _runout_at(d: dict, t: float) -> float:
    for tt, r in d["runout_per_s"]:
        if tt >= t - 1e-9:
            return r
    return d["runout_per_s"][-1][1]


def replay(out: str, traces: list[str], end: float | None) -> dict:
    from benchmarks.bench_stop_front_gaps import stop as gap_stop

    runs = []
    for f in traces:
        d = json.loads(Path(f).read_text())
        e = end or d["end_time"]
        last = d["rows"][-1]
        fin_run, fin_foot = d["runout_m"], d["footprint_cells"]
        r = {"scene": d["scene"], "overrides": d["overrides"], "trace": Path(f).name, "end_time": e,
             "final_t": last[0], "final_steps": last[1], "final_runout_m": fin_run, "final_footprint": fin_foot,
             "stops": []}
        g = dict(d, stop_ke_fraction=FRAC, rows=[(x[0], x[2], x[3], x[4], x[5]) for x in d["rows"]])
        t, n_foot, why = gap_stop(g, 4.0, e)
        steps = next((x[1] for x in d["rows"] if x[0] >= t), last[1])
        runout = _runout_at(d, t)
        r["stops"].append({"rule": "main: gap window, FRONT_GAPS 4", "t": t, "steps": steps, "footprint": n_foot,
                           "runout_m": runout, "footprint_vs_final": n_foot / fin_foot - 1,
                           "runout_vs_final": runout / fin_run - 1, "why": why})
        for label, kw in VARIANTS:
            if kw.get("origin", True) and len(d["rows"][0]) < 8:  # a trace of R from the centroid only
                kw = dict(kw, origin=False)
                label += " (trace of R from the release's centroid only)"
            t, steps, foot, why = _projection_stop(d, e, **kw)
            runout = _runout_at(d, t)
            r["stops"].append({"rule": label, "t": t, "steps": steps, "footprint": foot, "runout_m": runout,
                               "footprint_vs_final": foot / fin_foot - 1, "runout_vs_final": runout / fin_run - 1,
                               "why": why})
        runs.append(r)
    res = {"what": __doc__.strip().splitlines()[0], "machine": machine(), "runs": runs}
    emit(res, out)
    return res


def table(out: str, ref: str, runs: list[str]) -> dict:
    rf = json.loads(Path(ref).read_text())
    rf = {k: v for k, v in rf.items() if k not in ("rows", "runout_per_s")}
    rows = []
    for f in runs:
        r = json.loads(Path(f).read_text())
        r = {k: v for k, v in r.items() if k not in ("rows", "runout_per_s")}
        r.update(runout_vs_ref=r["runout_m"] / rf["runout_m"] - 1,
                 footprint_vs_ref=r["footprint_cells"] / rf["footprint_cells"] - 1)
        if "summary_runout_m" in r and "summary_runout_m" in rf:
            r["summary_runout_vs_ref"] = r["summary_runout_m"] / rf["summary_runout_m"] - 1
        rows.append(r)
    res = {"what": __doc__.strip().splitlines()[0], "reference": rf, "runs": rows, "machine": machine()}
    emit(res, out)
    return res


if __name__ == "__main__":
    a = sys.argv[1:]
    if a[0] == "trace":
        d, rows, reach, _, _ = _trace_run(a[1], a[2], a[3:])
        d.update(rows=rows, runout_per_s=reach)
        Path(a[2]).write_text(json.dumps(d))
        print(json.dumps({k: v for k, v in d.items() if k not in ("rows", "runout_per_s", "machine")}))
    elif a[0] == "run":
        run(a[1], a[2], a[3:])
    elif a[0] == "replay":
        end = float(a[a.index("--end") + 1]) if "--end" in a else None
        files = [x for i, x in enumerate(a[2:]) if x != "--end" and (i == 0 or a[2:][i - 1] != "--end")]
        replay(a[1], files, end)
    else:
        table(a[1], a[2], a[3:])
