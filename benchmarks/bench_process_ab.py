"""Whole-process wall time and the share of gridding + snapshots, two checkouts in turn (a
benchmark, not a test).

    python benchmarks/bench_process_ab.py SCENARIO --base /path/to/old/checkout [--after .]
        [--repeat 3] [--tag NAME] [--out benchmarks/results/process_ab_NAME.json]

``runout run SCENARIO`` in fresh subprocesses with ``PYTHONPATH`` on each checkout, alternating
(before, after, before, ...) ``--repeat`` times: median wall time and child CPU seconds (user +
system, less sensitive to other load), the run's particles, steps, simulated time, runout and
peaks. Then one run of each under cProfile: the cumulative seconds of ``Recorder.step`` (the
per-step gridding and peak fold), ``Recorder.__call__`` (the output times' grids and the
snapshot frames) and ``SnapshotWriter.close``, and their share of the profiled total; with the
scatter, gridding lengths, peak fold, snapshot frames and end-of-run products apart, and the
physics (the right-hand side's passes, the Verlet fill, the Runge-Kutta stages) and the
process floor (everything outside ``simulate`` and the products). Each checkout's Numba cache
must be warm (run it once first): the first run of a checkout at a new path compiles its
kernels. ``--path LINE.shp``: the runout along that path (AIMEC: footprint cells above 0.1 m
within 50 m of the line, projected on it) of both checkouts' ``max_depth.tif``, their footprint
IoU, and the largest cell difference of ``max_depth`` and ``max_speed`` over the raster's
maximum; ``--avaframe-pft``: a peak-thickness raster of AvaFrame on the same grid, the IoU of
each checkout's footprint with it. Prints JSON with the machine and the load average before
every run.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.bench_rhs import emit, machine  # noqa: E402


def _run(tree: Path, scen: Path, out: Path, prof: Path | None = None):
    shutil.rmtree(out, ignore_errors=True)
    _LOADS.append({"run": f"{tree.name}{' cProfile' if prof else ''}", "load_1m": os.getloadavg()[0]})
    cmd = [sys.executable] + (["-m", "cProfile", "-o", str(prof)] if prof else []) + \
        ["-m", "runout.cli", "run", str(scen), "--out", str(out)]
    r0, t0 = os.times(), time.perf_counter()
    p = subprocess.run(cmd, cwd=tree, env=dict(os.environ, PYTHONPATH=str(tree)), capture_output=True, text=True)
    wall, r1 = time.perf_counter() - t0, os.times()
    if p.returncode != 0:
        raise SystemExit(f"{tree}: runout run failed:\n{p.stderr[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    cpu = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    return wall, cpu, {k: s[k] for k in ("n_particles", "n_steps", "sim_time_s", "runout_m", "max_depth_m",
                                         "max_speed_ms")}


_LOADS: list[dict] = []


def _shares(prof: Path) -> dict:
    import pstats

    st = pstats.Stats(str(prof)).stats
    total = max(v[3] for v in st.values())

    def cum(name: str, where: str) -> float:
        return sum(v[3] for k, v in st.items() if k[2] == name and where in k[0])

    out = cum("step", "outputs.py") + cum("__call__", "outputs.py") + cum("close", "engine/io.py")
    return {"profiled_total_s": total, "gridding_and_snapshots_s": out, "share": out / total,
            "scatter_s": cum("scatter", "gridding"), "grid_lengths_s": cum("grid_lengths", "gridding"),
            "update_peaks_s": cum("update_peaks", "gridding"), "snapshot_frames_s": cum("frame", "engine/io.py"),
            "write_outputs_s": cum("write_outputs", "products"),
            "physics_s": {k: cum(k, f) for k, f in (("depth", "sph.py"), ("pressure_forces", "sph.py"),
                                                    ("_verlet_fill", "neighbours.py"), ("stage", "integrators.py"),
                                                    ("terrain_friction", "rhs.py"))},
            "simulate_s": cum("simulate", "solver.py"),
            "floor_s": total - cum("simulate", "solver.py") - cum("write_outputs", "products")}


def _compare(dirs: dict, line_shp: Path | None, pft: Path | None) -> dict:
    """The checkouts' peak rasters against each other (and AvaFrame's footprint)."""
    from benchmarks.bench_real_paths import THRESHOLD, _grid, compare

    (kb, db), (ka, da) = dirs.items()
    res: dict = {}
    for name in ("max_depth", "max_speed"):
        b, _, _, gb = _grid(db / f"{name}.tif")
        a, _, _, ga = _grid(da / f"{name}.tif")
        b, a = np.nan_to_num(b), np.nan_to_num(a)
        res[f"{name}_max_diff_over_max"] = float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))
    fb = np.nan_to_num(_grid(db / "max_depth.tif")[0]) > THRESHOLD
    fa = np.nan_to_num(_grid(da / "max_depth.tif")[0]) > THRESHOLD
    res["footprint_iou_after_vs_before"] = float((fa & fb).sum() / max((fa | fb).sum(), 1))
    if line_shp is not None:
        import pyogrio
        import shapely

        _, _, wkb, _ = pyogrio.raw.read(line_shp)
        g = shapely.from_wkb(wkb[0])
        g = g if g.geom_type == "LineString" else max(g.geoms, key=lambda q: q.length)
        line = np.asarray(g.coords)[:, :2]
        ref = pft if pft is not None else db / "max_depth.tif"
        for k, d in dirs.items():
            c = compare(d / "max_depth.tif", ref, line)
            res[k] = {"runout_path_m": c["engine_runout_path_m"], "footprint_m2": c["engine_footprint_m2"]}
            if pft is not None:
                res[k].update(iou_vs_avaframe=c["iou"], avaframe_runout_path_m=c["avaframe_runout_path_m"])
        rb, ra = res[kb]["runout_path_m"], res[ka]["runout_path_m"]
        if rb:
            res["runout_path_diff_pct"] = 100.0 * (ra - rb) / rb
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--base", type=Path, required=True, help="the checkout before the change")
    ap.add_argument("--after", type=Path, default=ROOT, help="the checkout after it (default: this one)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tag", default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--path", type=Path, default=None, help="a path line (.shp) for the runout along it")
    ap.add_argument("--avaframe-pft", type=Path, default=None, help="AvaFrame's peak thickness on the same grid")
    ap.add_argument("--no-profile", action="store_true", help="skip the cProfile runs")
    ap.add_argument("--note", default="")
    a = ap.parse_args(argv)
    trees = {"before": a.base.resolve(), "after": a.after.resolve()}
    scen = a.scenario.resolve()
    load0 = os.getloadavg()
    wall = {k: [] for k in trees}
    cpu = {k: [] for k in trees}
    summ: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.repeat):
            for k, tree in trees.items():
                w, c, s = _run(tree, scen, Path(tmp) / k)
                wall[k].append(w)
                cpu[k].append(c)
                summ[k] = s
                print(f"{k} run {i + 1}: {w:.2f} s wall, {c:.2f} s CPU", file=sys.stderr, flush=True)
        comparison = _compare({k: Path(tmp) / k for k in trees}, a.path, a.avaframe_pft)
        shares = {}
        for k, tree in trees.items():
            if a.no_profile:
                shares[k] = None
                continue
            prof = Path(tmp) / f"{k}.prof"
            _run(tree, scen, Path(tmp) / k, prof)
            shares[k] = _shares(prof)
    res = {"machine": machine(), "scenario": str(a.scenario), "repeat": a.repeat, "note": a.note,
           "threads": os.environ.get("NUMBA_NUM_THREADS", "default"), "load_avg_start": load0,
           "load_avg_end": os.getloadavg(), "loads": _LOADS, "comparison": comparison,
           **{k: {"checkout": str(trees[k]), "median_wall_s": statistics.median(wall[k]), "walls_s": sorted(wall[k]),
                  "median_cpu_s": statistics.median(cpu[k]), "summary": summ[k], "cprofile": shares[k]}
              for k in trees}}
    out = a.out or (ROOT / "benchmarks" / "results" / f"process_ab_{a.tag or scen.stem}.json")
    emit(res, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
