"""Time-step rule, resolution and stop rule chosen by measured convergence (issue 18 items 2-4;
a benchmark, not a test).

    python benchmarks/bench_convergence.py stop --scenes incline avaAlr ... [--out ...]
    python benchmarks/bench_convergence.py timestep --scenes incline avaAlr ... [--cfl 0.25 0.125 0.0625]
    python benchmarks/bench_convergence.py resolution --scenes avaAlr yu_tung_road_like [--spacing 1 1.5 2 3] [--particles 3000]

Scenes: ``incline`` (scenarios/incline_voellmy.toml: the incline of bench_vs_avaframe.py, 5 m
cells, Voellmy mu 0.2 / xi 1000, dry), ``yu_tung_road_like``, ``trondheim_flume_rack`` (two
phases) and ``trondheim_flume_rack_one_phase`` as shipped, and the two real paths ``avaAlr``
and ``avaWog`` of ``--data`` (default ``<repo>/../shared/peers/data``; EPSG:31287, release
Shapefile with its ``thickness`` attribute), run as issue 18 ran them: ``fidelity =
"standard"``, Voellmy mu 0.155 / xi 4000, dry (``solid_fraction = 1``). Every run writes no
product (the outputs are not what is measured) and uses one thread; one run at a time.

Measured per run, from the peak-depth raster: the runout and the footprint area. Real paths:
as AIMEC measures it, the cells of peak depth > 0.1 m within 50 m of the AIMEC path
(``Inputs/LINES/path_aimec.shp``, oriented downhill, its last segment extended) projected on
it, the largest path coordinate. The incline: the far edge of the farthest cell of peak depth
> 0.1 m minus the release's upslope edge (x = 50 m), as bench_vs_avaframe.py. The other scenes:
the straight-line distance from the release's downslope edge to the farthest cell of peak depth
> ``report.front_threshold``. Footprint area: the cells over the same threshold. Also the largest
peak speed, the steps, the simulated time and the stop reason (deterministic: these, not the
wall time, are the cost; the wall time is recorded, on a loaded 2-core machine).

Every run also traces, at each step, what the stop rules look at (kinetic energy over its
peak, the volume faster than 0.1 m/s, the speed exceeded by 1 % of the volume) and, at each
output time, the runout and footprint area so far. The rules are deterministic functions of
that trace and the flow before a stop does not depend on the rule, so one run to a long
``end_time`` (``stop``: ``stop_ke_fraction = 0``) gives what every rule would have stopped at
(``stop_of``: simulated time, steps, runout and footprint at the first output time at or after
the rule fires) against the final deposit. ``timestep`` and ``resolution`` runs stop by the
preset's rule and report the other rules from their traces likewise.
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

REAL = {"avaAlr": ("Inputs/avaAlr.tif", "Inputs/REL/relAlr.shp"),
        "avaWog": ("Inputs/avaWog.asc", "Inputs/REL/relWog.shp")}
SHIPPED = {"incline": "incline_voellmy", "yu_tung_road_like": "yu_tung_road_like",
           "trondheim_flume_rack": "trondheim_flume_rack",
           "trondheim_flume_rack_one_phase": "trondheim_flume_rack_one_phase"}
AIMEC_THRESHOLD = 0.1  # peak depth of the AIMEC / AvaFrame footprint (m)
AIMEC_CORRIDOR = 100.0  # full width: cells within 50 m of the path
RULES = ("energy", "energy_and_moving", "energy_and_reach", "energy_and_front")
WINDOW = 5  # energy_and_front: output intervals without growth of the footprint (engine/solver.py)


def scenario(name: str, data: Path, end_time: float | None = None, **numerics):
    """(Scenario, base_dir, runout measure) of a scene, products off."""
    from engine.config import load_scenario

    if name in REAL:
        dem, rel = REAL[name]
        d = data / name
        raw = {"scenario": {"name": name, "end_time": 400.0, "output_interval": 1.0, "dimension": 2},
               "terrain": {"dtm": str(d / dem), "crs": "EPSG:31287"},
               "release": {"polygon": str(d / rel), "solid_fraction": 1.0, "p_rel": 0.0},
               "material": {"rho_s": 2000.0, "rho_w": 1000.0},
               "model": {"phases": 1, "rheology": {"law": "voellmy", "mu": 0.155, "xi": 4000.0},
                         "pore_pressure": {"model": "none"}},
               "numerics": {"fidelity": "standard"}}
        scn, base = load_scenario(raw), d
    else:
        base = ROOT / "scenarios"
        scn = load_scenario(base / f"{SHIPPED[name]}.toml")
    scn.report.snapshots = False
    scn.report.quicklook = False
    scn.numerics.threads = 1
    if end_time is not None:
        scn.scenario.end_time = end_time
    for k, v in numerics.items():
        setattr(scn.numerics, k, v)
    return scn, base


class Measure:
    """Runout and footprint area of a peak-depth raster, per the scene's definition (module doc)."""

    def __init__(self, name: str, scene, data: Path, threshold: float):
        from engine import gis

        ter = scene.terrain
        self.xs, self.ys = ter.cell_centres()
        self.cell_area = ter.dx * ter.dy
        self.cell = min(ter.dx, ter.dy)
        self.line = None
        self.kind = "straight"
        self.thr = threshold
        self.origin = np.asarray(scene.origin, float)
        if name in REAL:
            vec = gis.read_vector(data / name / "Inputs/LINES/path_aimec.shp", ter, "path", gis.LINES)
            line = gis.polyline(vec, "path")
            z = ter.sample(line[[0, -1]])[:, 0]
            if z[0] < z[-1]:
                line = line[::-1]
            seg = line[-1] - line[-2]
            line = np.vstack([line, line[-1] + 5000.0 * seg / np.hypot(*seg)])
            self.line, self.kind, self.thr = line, "aimec", AIMEC_THRESHOLD
        elif name == "incline":
            self.kind, self.thr = "incline", AIMEC_THRESHOLD

    def __call__(self, peak: np.ndarray) -> tuple[float, float]:
        from engine.scores import runout_along

        wet = peak > self.thr
        area = float(wet.sum()) * self.cell_area
        if not wet.any():
            return 0.0, area
        if self.kind == "aimec":
            return float(runout_along(wet, self.xs, self.ys, self.line, AIMEC_CORRIDOR) or 0.0), area
        iy, ix = np.nonzero(wet)
        if self.kind == "incline":
            return float(self.xs[ix].max() + 0.5 * self.cell - 50.0), area
        return float(np.hypot(self.xs[ix] - self.origin[0], self.ys[iy] - self.origin[1]).max()), area


from engine.solver import tail_speed  # noqa: E402 - after the sys.path insert


class Tracer:
    """The recorder, plus the trace the stop rules read (module doc)."""

    def __init__(self, rec, measure: Measure, rho: float, dt_out: float):
        self.rec, self.measure, self.rho, self.dt_out = rec, measure, rho, dt_out
        self.steps: list[tuple] = []  # (t, step, ke, moving fraction, v01)
        self.outputs: list[tuple] = []  # (t, step, runout, area)
        self.n = 0
        self.max_speed = 0.0
        self.x_grid = None
        self.n_gridded = 0

    def step(self, P, rhs0, t):
        act = P.active
        # the peaks are gridded once a node has moved half a cell since the last gridding (and at
        # every output time, by the recorder): the study's cost follows the flow, as issue 18
        # item 1 asks of the engine; a CFL or spacing change then grids as often per metre moved
        if self.x_grid is None or self.x_grid.shape != P.x.shape or \
                float(np.abs(P.x[act] - self.x_grid[act]).max(initial=0.0)) > 0.5 * self.measure.cell:
            self.rec.step(P, rhs0, t)
            self.x_grid = P.x.copy()
            self.n_gridded += 1
        vol, sp = P.vol[act], rhs0.speed[act]
        total = float(vol.sum())
        ke = 0.5 * self.rho * float((vol * sp * sp).sum())
        moving = float(vol[sp > 0.1].sum()) / total if total > 0 else 0.0
        v01 = tail_speed(rhs0.speed, P.vol, act)
        self.steps.append((t, self.n, ke, moving, v01))
        self.max_speed = max(self.max_speed, float(sp.max()) if sp.size else 0.0)
        self.n += 1

    def __call__(self, snap):
        self.rec(snap)
        r, a = self.measure(self.rec.max_depth)
        self.outputs.append((snap["t"], self.n - 1, r, a, self.rec.footprint_cells()))

    def footprint_cells(self) -> int:
        return self.rec.footprint_cells()

    @property
    def threshold(self) -> float:
        """The front threshold the stop rule's front reach reads (engine/solver.py, ``Observer``)."""
        return self.rec.threshold

    def front_frame(self):
        return self.rec.front_frame()

    def trace(self) -> list[dict]:
        """Per output time: t, steps, runout, footprint, and the stop rules' inputs then."""
        by_t = {round(s[0], 9): s for s in self.steps}
        out = []
        for t, n, r, a, _ in self.outputs:
            s = by_t.get(round(t, 9))
            out.append({"t": t, "steps": n, "runout_m": r, "footprint_m2": a,
                        **({"ke": s[2], "moving": s[3], "v01": s[4]} if s else {})})
        return out


def stop_of(tr: Tracer, rule: str, ke_frac: float, end_time: float, cell: float) -> dict | None:
    """Where ``rule`` would have stopped the traced run (module doc), None if it never fires."""
    peak = 0.0
    hist: list[tuple] = []  # (t, ke) at output times, as the solver keeps them
    out_t = [o[0] for o in tr.outputs]
    grew = []  # per output: index of the last growth of the recorder's footprint
    last = -1
    for i, o in enumerate(tr.outputs):
        if o[4] > last:
            last, g = o[4], i
        grew.append(g)
    for t, n, ke, moving, v01 in tr.steps:
        peak = max(peak, ke)
        k = int(np.searchsorted(out_t, t - 1e-9))
        if k < len(out_t) and abs(out_t[k] - t) < 1e-9 and (not hist or hist[-1][0] != t):
            hist.append((t, ke))
        if not (peak > 0 and ke < ke_frac * peak and t > 2 * tr.dt_out):
            continue
        if rule == "energy_and_front":
            i = int(np.searchsorted(out_t, t + 1e-9)) - 1  # the last output at or before t
            fire = i >= 0 and i - grew[i] >= WINDOW
        else:
            fire = rule == "energy" or moving < 0.01
        if not fire and rule == "energy_and_reach":
            fire = reach_below(hist, t, ke, v01, end_time, cell)
        if fire:
            k = min(int(np.searchsorted(out_t, t - 1e-9)), len(out_t) - 1)
            return {"t_s": t, "steps": n, "runout_m": tr.outputs[k][2], "footprint_m2": tr.outputs[k][3]}
    return None


def reach_below(hist, t, ke, v01, end_time, cell) -> bool:
    from engine.solver import creep_reach

    if len(hist) < 2:
        return False
    (t0, k0) = hist[-2] if hist[-1][0] == t else hist[-1]
    return creep_reach(v01, ke, k0, t - t0, end_time - t) < cell


def run(name: str, data: Path, end_time: float | None = None, spacing_cells: float | None = None,
        **numerics) -> dict:
    from engine.api import build_scene, make_entrainment, prepare
    from engine.outputs import Recorder
    from engine.solver import simulate

    scn, base = scenario(name, data, end_time, **numerics)
    if spacing_cells is not None:  # a multiple of the DTM cell
        probe = build_scene(scn, base)
        cell = min(probe.terrain.dx, probe.terrain.dy)
        scn.numerics.spacing = spacing_cells * cell
    scene = build_scene(scn, base)
    phys, num, P, choice = prepare(scn, scene)
    rec = Recorder(scene.terrain, scn.scenario.dimension, num.kernel_id, scene.origin,
                   scn.report.front_threshold, phys.rho_b, scn.terrain.kind is not None,
                   kernel_scale=num.kernel_scale, sink=None, smoothing_factor=scn.numerics.smoothing_factor)
    measure = Measure(name, scene, data, scn.report.front_threshold)
    tr = Tracer(rec, measure, phys.rho, scn.scenario.output_interval)
    ero = make_entrainment(scn, scene)
    rec.erosion = ero
    t0 = time.perf_counter()
    res = simulate(P, scene.terrain, scene.walls, phys, num, scn.scenario.end_time, scn.scenario.output_interval,
                   on_output=tr, erosion=ero)
    wall = time.perf_counter() - t0
    runout, area = measure(rec.max_depth)
    ke_frac = scn.numerics.stop_ke_fraction or 0.01
    out = {"scene": name, "time_step": num.time_step, "cfl": num.cfl, "stop_rule": num.stop_rule,
           "stop_ke_fraction": scn.numerics.stop_ke_fraction, "end_time_s": scn.scenario.end_time,
           "spacing_m": scene.spacing, "cell_m": measure.cell, "spacing_cells": scene.spacing / measure.cell,
           "n_particles": int(scene.n), "steps": res.n_steps, "sim_time_s": res.t, "stop_reason": res.stop_reason,
           "runout_m": runout, "footprint_m2": area, "max_speed_ms": float(np.nanmax(rec.max_speed)),
           "runout_kind": measure.kind, "wall_s_loaded": wall, "n_peak_griddings": tr.n_gridded,
           "rules": {r: stop_of(tr, r, ke_frac, scn.scenario.end_time, stop_length(scene)) for r in RULES},
           "trace": tr.trace()}
    return out


def stop_length(scene) -> float:
    from engine.assemble import stop_length as sl

    return sl(scene)


def rel(a: float, b: float) -> float | None:
    return (a - b) / b if b else None


def pct(x) -> str:
    return "—" if x is None else f"{100 * x:+.2f} %"


def tables(paths: list[Path]) -> str:
    """Markdown tables of result files (docs/accuracy-vs-cost.md)."""
    lines = []
    for p in paths:
        d = json.loads(Path(p).read_text())
        runs = d["runs"]
        lines.append(f"\n`{Path(p).name}` ({d['study']}):\n")
        if d["study"] == "stop":
            lines.append("| scene | rule | stops at (s) | steps | runout | footprint |")
            lines.append("|---|---|---|---|---|---|")
            for r in runs:
                lines.append(f"| {r['scene']} | final deposit ({r['end_time_s']:g} s) | {r['sim_time_s']:.1f} | "
                             f"{r['steps']} | {r['runout_m']:.1f} m | {r['footprint_m2']:.0f} m² |")
                for k, v in r["rules"].items():
                    if v is None:
                        lines.append(f"| | {k} | not before end_time | | | |")
                    else:
                        lines.append(f"| | {k} | {v['t_s']:.1f} | {v['steps']} | {pct(v['runout_change'])} | "
                                     f"{pct(v['footprint_change'])} |")
            continue
        by_scene: dict[str, list] = {}
        for r in runs:
            by_scene.setdefault(r["scene"], []).append(r)
        lines.append("| scene | rule | CFL | spacing (cells) | particles | steps | simulated s | runout | "
                     "footprint | max speed |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|")
        for scene, rs in by_scene.items():
            if d["study"] == "timestep":
                ref = min((r for r in rs if r["time_step"] == "thesis"), key=lambda r: r["cfl"])
            else:
                ref = min(rs, key=lambda r: r["spacing_m"])
            for r in rs:
                lines.append(f"| {scene} | {r['time_step']} | {r['cfl']:g} | {r['spacing_cells']:.2g} | "
                             f"{r['n_particles']} | {r['steps']} | {r['sim_time_s']:.1f} | {r['runout_m']:.1f} m "
                             f"({pct(rel(r['runout_m'], ref['runout_m']))}) | "
                             f"{pct(rel(r['footprint_m2'], ref['footprint_m2']))} | "
                             f"{pct(rel(r['max_speed_ms'], ref['max_speed_ms']))} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("study", choices=["stop", "timestep", "resolution", "one", "tables"])
    ap.add_argument("files", nargs="*", help="tables: result files to print as Markdown")
    ap.add_argument("--scenes", nargs="+", default=["incline", "avaAlr"])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "peers" / "data")
    ap.add_argument("--cfl", nargs="+", type=float, default=[0.25, 0.125, 0.0625])
    ap.add_argument("--rules", nargs="+", default=["thesis", "lagrangian"])
    ap.add_argument("--spacing", nargs="*", type=float, default=[1.0, 1.5, 2.0, 3.0])
    ap.add_argument("--particles", nargs="*", type=int, default=[],
                    help="resolution: also runs at these release counts (numerics.particles; the presets "
                         "before they followed the DTM cell: 800 / 3000 / 12000 on every path)")
    ap.add_argument("--stop-rule", default="energy", help="timestep / resolution: the runs' stop rule")
    ap.add_argument("--end-time", type=float, default=None, help="stop: the long end_time (default 4x the scene's)")
    ap.add_argument("--set", nargs="*", default=[], help="numerics overrides KEY=VALUE (one)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    if a.study == "tables":
        print(tables(a.files))
        return 0
    import numba

    from benchmarks.bench_rhs import emit, machine

    numba.set_num_threads(1)
    out = {"study": a.study, "machine": {**machine(), "threads": 1, "note": "loaded machine (~6 engineers on 2 cores)"},
           "runs": []}

    def log(r):
        if a.study != "stop":
            r.pop("trace", None)  # the stop study keeps its trace (the rules' inputs at output times)
        out["runs"].append(r)
        print(json.dumps(r), file=sys.stderr, flush=True)
        if a.out:
            emit(out, a.out)

    for name in a.scenes:
        if a.study == "one":
            kw = {}
            for kv in a.set:
                k, v = kv.split("=", 1)
                kw[k] = float(v) if k in ("cfl", "stop_ke_fraction") else v
            log(run(name, a.data, a.end_time, **kw))
        elif a.study == "stop":
            scn, _ = scenario(name, a.data)
            end = a.end_time or 4.0 * scn.scenario.end_time
            # the time step of the measurements' start (thesis, CFL 0.25), the same for every scene
            r = run(name, a.data, end, stop_ke_fraction=0.0, time_step="thesis", cfl=0.25)
            r["stop_ke_fraction"] = 0.01  # the rules of the trace use the default fraction
            for v in r["rules"].values():
                if v is not None:
                    v["runout_change"] = rel(v["runout_m"], r["runout_m"])
                    v["footprint_change"] = rel(v["footprint_m2"], r["footprint_m2"])
            log(r)
        elif a.study == "timestep":
            for rule in a.rules:
                for cfl in a.cfl:
                    log(run(name, a.data, time_step=rule, cfl=cfl, stop_rule=a.stop_rule))
        else:
            for s in a.spacing:
                log(run(name, a.data, spacing_cells=s, stop_rule=a.stop_rule))
            for n in a.particles:
                log(run(name, a.data, particles=n, stop_rule=a.stop_rule))
    emit(out, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
