"""Lateral spreading against the numerical viscosity settings (a benchmark, not a test).

    python benchmarks/bench_lateral_spreading.py [--out benchmarks/results/lateral_spreading.json]
        [--only incline|bend|bend_fast]

Measures, for each setting of ``numerics.artificial_viscosity`` (Monaghan's alpha),
``numerics.velocity_mixing`` (c_lat) and ``numerics.smoothing`` / ``numerics.spacing``:

- ``incline``: scenarios/incline_voellmy.toml (an open 30 deg slope, 5 m cells) at
  mu 0.2 / xi 1000 and mu 0.155 / xi 4000: the widest cross-section and the area of the
  cells whose peak depth (over the output times) exceeds 0.01, 0.1 and 0.5 m, the runout
  at 0.1 m (far cell edge minus the release's upslope edge, x = 50 m), the wall time.
- ``bend``: the channel bend of tests/verification/test_channel_bend.py (B = 10 m,
  R = 50 m, 3 m banks, 1 m cells), mu 0.2 / xi 200: the super-elevation against
  V^2 B cos(theta) / (g R) at the quasi-steady output times, the farthest node from the
  centreline, the largest fraction of the volume beyond the bank crest.
- ``bend_fast``: the same bend at mu 0.155 / xi 4000, where the closed form's
  super-elevation (3.5-6.5 m) exceeds the banks: the largest fraction of the volume beyond
  the crest at an output time (every 0.25 s), the area beyond the crest with a peak depth > 0.1 m (the
  footprint outside the channel), the wetted area in all, the farthest wet cell from the
  centreline and the largest smoothing length. ``spacing = 2.5`` puts 4 nodes across the
  channel, as the standard spacing (one DTM cell) does in a gully 20 m wide on a 5 m DTM.

Prints JSON (machine, threads, rows) and writes it to ``--out``. One Numba thread.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

INCLINE_SETTINGS = [
    {}, {"artificial_viscosity": 0.0}, {"artificial_viscosity": 1.0}, {"artificial_viscosity": 5.0},
    {"smoothing": "constant"}, {"velocity_mixing": 10.0}, {"velocity_mixing": 100.0}, {"fidelity": "high"},
    {"smoothing_max_factor": 1.0}, {"artificial_viscosity": 5.0, "smoothing_max_factor": 1.0},
]
BEND_SETTINGS = [
    {}, {"artificial_viscosity": 0.0}, {"artificial_viscosity": 5.0}, {"smoothing": "constant"},
    {"velocity_mixing": 10.0}, {"velocity_mixing": 100.0}, {"smoothing_max_factor": 1.0},
    # 4 nodes across the channel (a gully a few cells wide on a 5 m DTM at the standard spacing)
    {"spacing": 2.5}, {"spacing": 2.5, "artificial_viscosity": 5.0}, {"spacing": 2.5, "smoothing": "constant"},
    {"spacing": 2.5, "smoothing_max_factor": 1.0}, {"spacing": 2.5, "velocity_mixing": 10.0},
    {"spacing": 2.5, "velocity_mixing": 100.0}, {"spacing": 2.5, "artificial_viscosity": 5.0, "smoothing_max_factor": 1.0},
    {"spacing": 1.25, "artificial_viscosity": 5.0}, {"spacing": 1.25},
]


def incline(numerics: dict, mu: float, xi: float) -> dict:
    from engine.api import simulate_scenario
    from engine.config import load_scenario

    d = tomllib.loads((ROOT / "scenarios" / "incline_voellmy.toml").read_text())
    d["numerics"].update(numerics)
    d["model"]["rheology"] = {"law": "voellmy", "mu": mu, "xi": xi}
    d["report"] = {"quicklook": False, "snapshots": False}
    scn = load_scenario(d)
    t0 = time.perf_counter()
    scene, rec, res, _ = simulate_scenario(scn)
    wall = time.perf_counter() - t0
    ter = scene.terrain
    xs, _ = ter.cell_centres()
    row = {"case": "incline", "mu": mu, "xi": xi, "numerics": numerics, "particles": int(scene.n),
           "steps": res.n_steps, "sim_time_s": round(res.t, 1), "stop_reason": res.stop_reason,
           "wall_s": round(wall, 2)}
    for th in (0.01, 0.1, 0.5):
        wet = rec.max_depth > th
        row[f"width_m_{th}"] = float(wet.sum(axis=0).max() * ter.dy)
        row[f"area_m2_{th}"] = float(wet.sum() * ter.dx * ter.dy)
        if th == 0.1:
            row["runout_m_0.1"] = float(xs[wet.any(axis=0)].max() + 0.5 * ter.dx - 50.0)
    return row


def bend(numerics: dict, mu: float, xi: float, case: str, output_interval: float = 1.0) -> dict:
    from tests.verification import test_channel_bend as tb

    t0 = time.perf_counter()
    scene, snaps, grids = tb.run_bend(Path(tempfile.mkdtemp()), numerics, mu, xi, output_interval)
    wall = time.perf_counter() - t0
    ter = scene.terrain
    xs, ys = ter.cell_centres()
    _, n_cell, _ = tb.channel_coords(*np.meshgrid(xs, ys))
    crest = tb.B / 2 + tb.RAMP
    over, nmax = [], 0.0
    for sn in snaps:
        a = sn["active"]
        _, n, _ = tb.channel_coords(sn["x"][:, 0], sn["x"][:, 1])
        over.append(float(sn["vol"][a & (np.abs(n) > crest)].sum() / sn["vol"][a].sum()))
        nmax = max(nmax, float(np.abs(n[a]).max()))
    peak = np.max(np.stack(grids), axis=0)
    row = {"case": case, "mu": mu, "xi": xi, "numerics": numerics, "particles": int(scene.n),
           "spacing_m": scene.spacing, "output_interval_s": output_interval, "wall_s": round(wall, 2), "overbank_max": round(max(over), 4),
           "n_max_m": round(nmax, 2),
           "area_beyond_crest_m2_0.1": float(((peak > 0.1) & (np.abs(n_cell) > crest)).sum() * ter.dx * ter.dy),
           "area_m2_0.1": float((peak > 0.1).sum() * ter.dx * ter.dy),
           "wet_n_max_m_0.1": float(np.abs(n_cell[peak > 0.1]).max()),
           "h_sm_max_m": float(max(sn["hsm"][sn["active"]].max() for sn in snaps))}
    ratios = []
    for i in tb.steady_times(snaps):
        dh, V2, _ = tb.tilt(snaps[i], tb.in_bend)
        if dh is not None:
            ratios.append([float(snaps[i]["t"]), round(dh, 3), round(tb.predicted(V2), 3),
                           round(dh / tb.predicted(V2), 3)])
    row["super_elevation_t_dh_closed_ratio"] = ratios
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", choices=["incline", "bend", "bend_fast"], default=None)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    import numba

    from benchmarks.bench_rhs import emit, machine

    numba.set_num_threads(1)
    rows = []
    if a.only in (None, "incline"):
        for mu, xi in ((0.2, 1000.0), (0.155, 4000.0)):
            rows += [incline(s, mu, xi) for s in INCLINE_SETTINGS]
    if a.only in (None, "bend"):
        rows += [bend(s, 0.2, 200.0, "bend") for s in BEND_SETTINGS[:9] + BEND_SETTINGS[-1:]]
    if a.only in (None, "bend_fast"):
        # peaks every 0.25 s: the flow moves ~5 m between outputs (AvaFrame's pft: every step)
        rows += [bend(s, 0.155, 4000.0, "bend_fast", 0.25) for s in BEND_SETTINGS]
    emit({"machine": {**machine(), "threads": 1}, "rows": rows}, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
