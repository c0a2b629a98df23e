"""Peak memory and answer time of the API and a worker for the hostile inputs of issue 12
(a benchmark, not a test).

    python benchmarks/bench_hostile.py [--redis-url redis://127.0.0.1:6379/13]
        [--out benchmarks/results/hostile.json]

API: for every case a fresh uvicorn (``service.app:app_from_env``, a temporary job store,
``RUNOUT_MAX_UPLOAD_MB = 5``, the default limits otherwise) takes one submission; reported are
the status, the field named, the time to the answer and the process's peak resident memory
(VmHWM) after it. Cases: a sparse GeoTIFF DTM declaring 8000 x 8000 and 100000 x 100000
cells, an 8000 x 8000 release raster, ``numerics.spacing = 0.005``, ``output_interval = 1e-6``
with ``end_time = 3``, a GeoJSON release whose CRS is a URL, and a valid job as the baseline.

Worker: the task function (``worker.execute.execute_job``) in a fresh process runs
``end_time = 3600`` with ``output_interval = 1`` (3600 output times, snapshots streamed) on a
100 x 100 DTM; reported are its peak resident memory and that after the job.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "service"))

import svc_rasters as R  # noqa: E402


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _hwm(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def api_case(redis_url: str, name: str, files: dict, scenario: dict) -> dict:
    import httpx

    store = tempfile.mkdtemp(prefix="bench-hostile-")
    port = _port()
    env = dict(os.environ, RUNOUT_REDIS_URL=redis_url, RUNOUT_JOB_STORE=store, RUNOUT_API_KEYS="north=k",
               RUNOUT_MAX_UPLOAD_MB="5", RUNOUT_QUEUE="bench-hostile", NUMBA_NUM_THREADS="1",
               PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "uvicorn", "--factory", "service.app:app_from_env", "--port",
                          str(port), "--log-level", "warning"], cwd=ROOT, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(300):
            try:
                if httpx.get(url + "/healthz", timeout=0.5).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.1)
        idle = _hwm(p.pid)
        parts = {k: (Path(v).name, Path(v).read_bytes()) for k, v in files.items()}
        times = []
        for _ in range(2):  # the first request of a fresh process also imports the engine and rasterio
            t0 = time.perf_counter()
            r = httpx.post(url + "/v1/jobs", files=parts, data={"scenario": json.dumps(scenario)},
                           headers={"X-API-Key": "k"}, timeout=300)
            times.append(round(time.perf_counter() - t0, 3))
        body = r.json()
        return {"case": name, "status": r.status_code, "field": (body.get("error") or {}).get("field"),
                "answer_s_first": times[0], "answer_s_second": times[1], "api_peak_rss_mb": round(_hwm(p.pid), 1),
                "api_idle_peak_mb": round(idle, 1)}
    finally:
        p.terminate()
        p.wait(timeout=20)


def worker_case() -> dict:
    code = r"""
import copy, json, sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[2])
import svc_rasters as R
from worker.store import JobStore, new_job_record, write_json_atomic
from worker.execute import execute_job
store = JobStore(sys.argv[1]).ensure()
jid = "cd" * 16
d = store.job_dir(jid)
(d / "inputs").mkdir(parents=True)
R.write_dtm(d / "inputs" / "dtm.tif", nx=100, ny=100, slope_deg=8.0)
R.write_release(d / "inputs" / "release.tif")
raw = copy.deepcopy(R.SCENARIO)
raw["scenario"].update(end_time=3600.0, output_interval=1.0)
raw["numerics"].update(particles=200, stop_ke_fraction=0.0)
raw["terrain"] = {"dtm": "inputs/dtm.tif"}
raw["release"]["raster"] = "inputs/release.tif"
write_json_atomic(d / "scenario.json", raw)
write_json_atomic(d / "job.json", new_job_record(jid, "north", "r" * 64, {}, "t", kind="job"))
t0 = time.perf_counter()
res = execute_job(store, jid)
dt = time.perf_counter() - t0
st = {l.split(":")[0]: l.split()[1] for l in Path("/proc/self/status").read_text().splitlines() if l.startswith(("VmHWM", "VmRSS"))}
rec = store.read_job(jid)
print(json.dumps({"status": res["status"], "run_s": round(dt, 1), "worker_peak_rss_mb": int(st["VmHWM"]) / 1024,
                  "worker_rss_after_mb": int(st["VmRSS"]) / 1024, "frames": 3600,
                  "snapshots_mb": (d / "outputs" / "snapshots.nc").stat().st_size / 2**20 if (d / "outputs" / "snapshots.nc").exists() else None,
                  "message": rec.get("message"), "sim_time_s": rec["summary"].get("sim_time_s"),
                  "n_steps": rec["summary"].get("n_steps")}))
"""
    store = tempfile.mkdtemp(prefix="bench-hostile-worker-")
    out = subprocess.run([sys.executable, "-c", code, store, str(ROOT / "tests" / "service")], cwd=ROOT,
                         env=dict(os.environ, NUMBA_NUM_THREADS="1", PYTHONPATH=str(ROOT)),
                         capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        return {"case": "worker end_time 3600", "error": out.stderr[-2000:]}
    return {"case": "worker end_time 3600, output_interval 1, 100 x 100 DTM", **json.loads(out.stdout.strip().splitlines()[-1])}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--redis-url", default="redis://127.0.0.1:6379/13")
    ap.add_argument("--out", default=None)
    ap.add_argument("--no-worker", action="store_true")
    a = ap.parse_args()
    d = Path(tempfile.mkdtemp(prefix="bench-hostile-in-"))
    dtm, rel = R.write_dtm(d / "dtm.tif"), R.write_release(d / "release.tif")
    huge, enormous = R.write_sparse(d / "huge.tif", 8000, 8000), R.write_sparse(d / "enormous.tif", 100_000, 100_000)
    gj = R.write_release_geojson(d / "release.geojson")
    g = json.loads(gj.read_text())
    g["crs"] = {"type": "name", "properties": {"name": "http://127.0.0.1:9/never-answers"}}
    url_gj = d / "url.geojson"
    url_gj.write_text(json.dumps(g))
    base = R.SCENARIO
    fine = json.loads(json.dumps(base))
    fine["numerics"] = {"fidelity": "screening", "spacing": 0.005}
    frames = json.loads(json.dumps(base))
    frames["scenario"].update(end_time=3.0, output_interval=1e-6)
    cases = [
        ("valid job (baseline)", {"dtm": dtm, "release": rel}, base),
        ("DTM 8000 x 8000 sparse GeoTIFF", {"dtm": huge, "release": rel}, base),
        ("DTM 100000 x 100000 sparse GeoTIFF", {"dtm": enormous, "release": rel}, base),
        ("release 8000 x 8000 sparse GeoTIFF", {"dtm": dtm, "release": huge}, base),
        ("numerics.spacing = 0.005", {"dtm": dtm, "release": rel}, fine),
        ("output_interval = 1e-6, end_time = 3", {"dtm": dtm, "release": rel}, frames),
        ("GeoJSON release, CRS a URL", {"dtm": dtm, "release": url_gj}, base),
    ]
    results = [api_case(a.redis_url, *c) for c in cases]
    if not a.no_worker:
        results.append(worker_case())
    out = {"machine": platform.node(), "cpus": os.cpu_count(), "numba_threads": os.environ.get("NUMBA_NUM_THREADS"),
           "load_1min": os.getloadavg()[0], "results": results}
    text = json.dumps(out, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
