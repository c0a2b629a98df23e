"""Cost of one time step on avaAlr, in-process: wall, steps, ms per step (a benchmark, not a test).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_step_overhead.py [--repeat 2] [--profile FILE]
        [--peers DIR] [--out FILE] [--label after]

The avaAlr path as ``bench_real_paths.py`` builds it (Voellmy mu 0.155 / xi 4000, dry, one
phase, up to 400 s, output every 5 s, fidelity standard) run through ``engine.api.run`` with
the default products (peak rasters gridded every step, snapshots, quicklook) into a temporary
folder, one thread. ``--profile`` runs it once more under cProfile and writes the stats.
Prints and writes JSON: machine, threads, load average before each run, per run wall (s),
steps, simulated time, ms per step, and a digest of summary.json's numbers and of every
raster's bytes (so that two code paths can be compared for identity).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

T_END, DT_OUT = 400.0, 5.0


def scenario(peers: Path):
    from engine.config import load_scenario

    d = peers / "data" / "avaAlr" / "Inputs"
    raw = {"scenario": {"name": "real-avaAlr", "end_time": T_END, "output_interval": DT_OUT, "dimension": 2},
           "terrain": {"dtm": str(d / "avaAlr.tif"), "crs": "EPSG:31287"},
           "release": {"polygon": str(d / "REL/relAlr.shp"), "solid_fraction": 1.0, "p_rel": 0.0},
           "model": {"phases": 1, "rheology": {"law": "voellmy", "mu": 0.155, "xi": 4000.0},
                     "pore_pressure": {"model": "none"}},
           "numerics": {"fidelity": "standard", "threads": 1}}
    return load_scenario(raw), d


def digest(out: Path, summary: dict) -> dict:
    """sha256 of every raster (.tif / .asc) and of summary.json's numbers bar the walls."""
    keep = {k: v for k, v in summary.items() if "wall" not in k and "steps_per_s" not in k}
    d = {"summary": hashlib.sha256(json.dumps(keep, sort_keys=True, default=str).encode()).hexdigest()}
    for f in sorted(out.iterdir()):
        if f.suffix in (".tif", ".asc", ".npy"):
            d[f.name] = hashlib.sha256(f.read_bytes()).hexdigest()
    return d


def one(peers: Path, profile: str | None = None) -> dict:
    from engine import api

    scn, base = scenario(peers)
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        t0 = time.perf_counter()
        if profile:
            import cProfile

            pr = cProfile.Profile()
            pr.enable()
            s = api.run(scn, base, out)
            pr.disable()
            pr.dump_stats(profile)
        else:
            s = api.run(scn, base, out)
        wall = time.perf_counter() - t0
        dg = digest(out, s)
    steps = s.get("n_steps") or s.get("steps")
    return {"wall_s": wall, "steps": steps, "sim_time_s": s.get("t_end_s", s.get("sim_time_s")),
            "stop_reason": s.get("stop_reason"), "ms_per_step": 1e3 * wall / steps if steps else None,
            "load_avg_before": load, "digest": dg, }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--warmup", type=int, default=1, help="untimed runs first (the kernels compile or load)")
    ap.add_argument("--profile", default=None)
    ap.add_argument("--peers", default=str(ROOT.parent / "shared" / "peers"))
    ap.add_argument("--label", default="run")
    ap.add_argument("--out", default=None)
    ap.add_argument("--no-overlap", action="store_true",
                    help="grid the peak rasters on the time loop's thread (the default decides by cores)")
    a = ap.parse_args(argv)
    if a.no_overlap:
        from engine import outputs

        outputs.OVERLAP_MIN_NODES = 1 << 62
    peers = Path(a.peers)
    for _ in range(a.warmup):  # compile / load the kernels from the cache, not timed
        one(peers)
    runs = [one(peers) for _ in range(a.repeat)]
    if a.profile:
        one(peers, a.profile)
    res = {"label": a.label, "machine": platform.node(), "cpu": platform.processor() or platform.machine(),
           "cores": os.cpu_count(), "threads": int(os.environ.get("NUMBA_NUM_THREADS", "0") or 0),
           "overlap": not a.no_overlap, "runs": runs}
    text = json.dumps(res, indent=2)
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
