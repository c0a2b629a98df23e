"""Ensemble throughput: members per minute of the incline at screening (a benchmark, not a test).

    python benchmarks/bench_ensemble.py [--members 8] [--workers 2] [--fidelity screening]
        [--repeat 3] [--mode service|pool] [--redis-url redis://127.0.0.1:6379/13] [--no-warmup]
        [--out benchmarks/results/ensemble.json]

Case: ``scenarios/incline_voellmy.toml`` (800 particles at screening), members a sweep of
``model.rheology.mu`` over [0.15, 0.5].

``--mode service`` (default): the real stack on localhost, as deployed: a uvicorn serving the
REST API and ``--workers`` Celery worker processes (concurrency 1, one Numba thread each) on
a Redis broker (``--redis-url``; a fresh queue name and a temporary job store, so nothing of
another run is touched). The incline's DTM and release are uploaded as GeoTIFFs rendered from
the scenario's generated terrain (the release raster covers the cells whose centres lie in
the release box), a base job is run, then (unless ``--no-warmup``) a two-member ensemble warms
every worker (imports, Numba cache), then the measured ensemble is submitted over HTTP; the
time runs from the POST to the ensemble's ``successful`` state (members and the aggregate of
their rasters).

``--mode pool``: no service; a local process pool of ``--workers`` processes runs
``engine.api.run`` for each member into a temporary folder (warmed the same way), timed from
the first submission to the last result.

The measured ensemble is submitted ``--repeat`` times (a new seed each time, so a new
ensemble of the same members). Reports members/min = members / median elapsed * 60 (and each
run's), each member's engine wall time and worker (of the last run), the machine's 1-minute
load average before each timed ensemble, as JSON with the machine and thread count;
parallel_efficiency = sum of the last run's member wall times / (its elapsed * workers).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import secrets
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "incline_voellmy.toml"
TERMINAL = {"successful", "failed", "dismissed"}


def mu_values(n: int) -> list[float]:
    return [round(0.15 + (0.5 - 0.15) * i / max(n - 1, 1), 4) for i in range(n)]


def base_raw(fidelity: str) -> dict:
    raw = tomllib.loads(SCENARIO.read_text())
    raw["numerics"]["fidelity"] = fidelity
    return raw


# ----------------------------------------------------------------------------- service mode
class Proc:
    """A child process in its own session, so that its whole tree can be stopped."""

    def __init__(self, name: str, args: list[str], env: dict, log_dir: Path):
        self.name = name
        self.log = log_dir / f"{name}.log"
        self._fh = open(self.log, "wb")
        self.p = subprocess.Popen(args, cwd=ROOT, env=env, stdout=self._fh, stderr=subprocess.STDOUT,
                                  start_new_session=True)

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self) -> None:
        for sig, wait in ((signal.SIGTERM, 20), (signal.SIGKILL, 5)):
            if not self.alive():
                break
            try:
                os.killpg(self.p.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.p.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        self._fh.close()

    def tail(self, n: int = 3000) -> str:
        try:
            return self.log.read_text(errors="replace")[-n:]
        except OSError:
            return ""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_inputs(raw: dict, folder: Path) -> tuple[Path, Path, dict]:
    """The scenario's generated terrain and its release box as GeoTIFFs; the HTTP scenario."""
    import numpy as np

    from engine import io
    from engine.config import load_scenario
    from engine.scene import build_scene

    scene = build_scene(load_scenario(raw), SCENARIO.parent)
    dtm, rel = folder / "dtm.tif", folder / "release.tif"
    io.write_geotiff(dtm, scene.terrain.z, scene.terrain, description="elevation (m)")
    io.write_geotiff(rel, np.where(scene.release_grid > 0, scene.release_grid, 0.0), scene.terrain,
                     description="release thickness (m)")
    http = copy.deepcopy(raw)
    http.pop("terrain")
    box = http["release"].pop("box")
    http["release"].pop("raster", None)
    return dtm, rel, {"scenario": http, "box": box}


def _wait(api, path: str, timeout: float) -> dict:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        r = api.get(path)
        r.raise_for_status()
        body = r.json()
        if body["status"] in TERMINAL:
            return body
        time.sleep(0.1)
    raise RuntimeError(f"{path} not finished after {timeout:g} s: {body.get('status')} {body.get('counts')}")


def run_service(a) -> dict:
    import httpx
    import redis

    from worker.app import make_celery
    from worker.settings import Settings

    try:
        redis.Redis.from_url(a.redis_url, socket_connect_timeout=2).ping()
    except Exception as e:
        raise SystemExit(f"no Redis at {a.redis_url} ({e}); start one or use --mode pool") from None
    tmp = Path(tempfile.mkdtemp(prefix="bench_ensemble_"))
    key = secrets.token_hex(12)
    queue = f"runout-bench-{secrets.token_hex(4)}"
    env = dict(os.environ)
    env.update({
        "RUNOUT_REDIS_URL": a.redis_url, "RUNOUT_JOB_STORE": str(tmp / "store"), "RUNOUT_QUEUE": queue,
        "RUNOUT_API_KEYS": f"bench={key}", "RUNOUT_MAX_MEMBERS": str(max(200, a.members)),
        "NUMBA_NUM_THREADS": str(a.threads),
        "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
    })
    (tmp / "store").mkdir()
    procs: list[Proc] = []
    client = make_celery(Settings(redis_url=a.redis_url, job_store=tmp / "store", queue=queue))
    host = socket.gethostname()
    try:
        names = [f"bench{i + 1}-{queue[-8:]}" for i in range(a.workers)]
        for name in names:
            procs.append(Proc(name, [sys.executable, "-m", "celery", "-A", "worker.app", "worker", "--concurrency", "1",
                                     "--hostname", f"{name}@%h", "-Q", queue, "--without-gossip",
                                     "--without-mingle", "--loglevel", "info"], env, tmp))
        port = _free_port()
        api_proc = Proc("uvicorn", [sys.executable, "-m", "uvicorn", "--factory", "service.app:app_from_env",
                                    "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"], env, tmp)
        procs.append(api_proc)
        t0 = time.perf_counter()
        pending = set(names)
        while pending:
            for p in procs:
                if not p.alive():
                    raise RuntimeError(f"{p.name} died:\n{p.tail()}")
            for rep in client.control.ping(destination=[f"{n}@{host}" for n in pending], timeout=0.5) or []:
                pending -= {k.split("@")[0] for k in rep}
            if time.perf_counter() - t0 > 90:
                raise RuntimeError(f"workers {sorted(pending)} not ready")
        url = f"http://127.0.0.1:{port}"
        while True:
            try:
                if httpx.get(url + "/healthz", timeout=0.5).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if not api_proc.alive() or time.perf_counter() - t0 > 90:
                raise RuntimeError(f"uvicorn not ready:\n{api_proc.tail()}")
            time.sleep(0.1)
        startup = time.perf_counter() - t0

        with httpx.Client(base_url=url, headers={"X-API-Key": key}, timeout=60) as api:
            dtm, rel, http = write_inputs(base_raw(a.fidelity), tmp)
            parts = {"dtm": ("dtm.tif", dtm.read_bytes(), "image/tiff"),
                     "release": ("release.tif", rel.read_bytes(), "image/tiff")}
            t1 = time.perf_counter()
            r = api.post("/v1/jobs", files=parts, data={"scenario": json.dumps(http["scenario"])})
            if r.status_code != 202:
                raise RuntimeError(f"job refused: {r.status_code} {r.text}")
            base = _wait(api, f"/v1/jobs/{r.json()['id']}", a.timeout)
            base_s = time.perf_counter() - t1
            if base["status"] != "successful":
                raise RuntimeError(f"base job {base['status']}: {base.get('message')}")
            warm_s = None
            if not a.no_warmup:  # one member per worker: imports and Numba's cache in every worker
                t1 = time.perf_counter()
                spec = {"base_job": base["id"], "sweeps": {"scenario.end_time": [4.0 + 0.1 * i for i in range(a.workers)]}}
                r = api.post("/v1/ensembles", json=spec)
                if r.status_code not in (200, 202):
                    raise RuntimeError(f"warm-up ensemble refused: {r.status_code} {r.text}")
                _wait(api, f"/v1/ensembles/{r.json()['id']}", a.timeout)
                warm_s = time.perf_counter() - t1
            mus = mu_values(a.members)
            elapsed, loads = [], []
            for rep in range(a.repeat):  # a new seed each time: a new ensemble of the same members
                spec = {"base_job": base["id"], "sweeps": {"model.rheology.mu": mus}, "seed": rep}
                loads.append(os.getloadavg()[0])
                t1 = time.perf_counter()
                r = api.post("/v1/ensembles", json=spec)
                if r.status_code != 202:
                    raise RuntimeError(f"ensemble refused: {r.status_code} {r.text}")
                done = _wait(api, f"/v1/ensembles/{r.json()['id']}", a.timeout)
                elapsed.append(time.perf_counter() - t1)
                if done["status"] != "successful":
                    raise RuntimeError(f"ensemble {done['status']}: {done.get('message')} {done.get('counts')}")
                print(f"  ensemble {rep + 1}: {elapsed[-1]:.2f} s", file=sys.stderr)
            members = []
            for m in done["members"]:
                job = api.get(f"/v1/jobs/{m['id']}").json()
                s = job.get("summary") or {}
                members.append({"mu": m["params"]["model.rheology.mu"], "worker": (job.get("worker") or "").split("@")[0],
                                "engine_wall_s": s.get("wall_s"), "run_s": (job.get("timings") or {}).get("run_s"),
                                "n_particles": s.get("n_particles"), "n_steps": s.get("n_steps"),
                                "runout_m": s.get("runout_m"), "stopped_at_s": s.get("stopped_at_s")})
        return {"mode": "service",
                "setup": f"uvicorn + {a.workers} Celery worker processes (concurrency 1, NUMBA_NUM_THREADS="
                         f"{a.threads}) on Redis {a.redis_url}, ensemble submitted over HTTP",
                "release_input": "GeoTIFF of the release box on the DTM's cells (centres inside the box)",
                "elapsed_s_runs": elapsed, "load_avg_1m_runs": loads, "startup_s": startup, "base_job_s": base_s, "warmup_s": warm_s,
                "members_list": members, "workers_used": sorted({m["worker"] for m in members})}
    finally:
        for p in procs:
            p.stop()
        client.close()
        try:  # the queue's own keys (task results expire by themselves)
            redis.Redis.from_url(a.redis_url).delete(queue, f"_kombu.binding.{queue}",
                                                      f"_kombu.binding_permanent.{queue}")
        except Exception:
            pass
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)


# ----------------------------------------------------------------------------- pool mode
def _pool_member(args: tuple[dict, float]) -> dict:
    raw, mu = args
    from engine import api
    from engine.config import load_scenario

    raw = copy.deepcopy(raw)
    raw["model"]["rheology"]["mu"] = mu
    with tempfile.TemporaryDirectory(prefix="bench_member_") as d:
        t0 = time.perf_counter()
        s = api.run(load_scenario(raw), SCENARIO.parent, Path(d) / "out")
        run_s = time.perf_counter() - t0
    return {"mu": mu, "worker": f"pid{os.getpid()}", "engine_wall_s": s["wall_s"], "run_s": run_s,
            "n_particles": s["n_particles"], "n_steps": s["n_steps"], "runout_m": s["runout_m"],
            "stopped_at_s": s["stopped_at_s"]}


def _pool_init(threads: int) -> None:
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    sys.path.insert(0, str(ROOT))


def run_pool(a) -> dict:
    raw = base_raw(a.fidelity)
    with ProcessPoolExecutor(a.workers, initializer=_pool_init, initargs=(a.threads,)) as ex:
        warm_s = None
        if not a.no_warmup:
            w = copy.deepcopy(raw)
            w["scenario"]["end_time"] = 4.0
            t1 = time.perf_counter()
            list(ex.map(_pool_member, [(w, 0.2)] * a.workers))
            warm_s = time.perf_counter() - t1
        elapsed, loads = [], []
        for _ in range(a.repeat):
            loads.append(os.getloadavg()[0])
            t1 = time.perf_counter()
            members = list(ex.map(_pool_member, [(raw, mu) for mu in mu_values(a.members)]))
            elapsed.append(time.perf_counter() - t1)
    return {"mode": "pool",
            "setup": f"NOT the service: a local ProcessPoolExecutor of {a.workers} processes running "
                     f"engine.api.run per member (NUMBA_NUM_THREADS={a.threads})",
            "elapsed_s_runs": elapsed, "load_avg_1m_runs": loads, "warmup_s": warm_s, "members_list": members,
            "workers_used": sorted({m["worker"] for m in members})}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--members", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=3, help="timed ensembles (the median is reported)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1, help="Numba threads of each worker")
    ap.add_argument("--fidelity", choices=["screening", "standard", "high"], default="screening")
    ap.add_argument("--mode", choices=["service", "pool"], default="service")
    ap.add_argument("--redis-url", default="redis://127.0.0.1:6379/13")
    ap.add_argument("--no-warmup", action="store_true", help="time cold workers (imports and Numba cache)")
    ap.add_argument("--timeout", type=float, default=900.0, help="limit of each wait (s)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "ensemble.json"))
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))

    r = run_service(a) if a.mode == "service" else run_pool(a)
    from benchmarks.bench_rhs import emit, machine

    walls = [m["engine_wall_s"] for m in r["members_list"] if m.get("engine_wall_s") is not None]
    elapsed = statistics.median(r["elapsed_s_runs"])
    res = {
        "machine": {**machine(), "threads": a.threads},
        "case": f"{SCENARIO.relative_to(ROOT)} at {a.fidelity}, sweep of model.rheology.mu over "
                f"{mu_values(a.members)}",
        "members": a.members, "workers": a.workers, "threads_per_worker": a.threads,
        "members_per_min": a.members / elapsed * 60.0,
        "members_per_min_runs": [a.members / e * 60.0 for e in r["elapsed_s_runs"]],
        "elapsed_s": elapsed,
        "member_engine_wall_s_mean": sum(walls) / len(walls) if walls else None,
        "parallel_efficiency": (sum(walls) / r["elapsed_s_runs"][-1] / a.workers) if walls else None,
        **r,
    }
    emit(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
