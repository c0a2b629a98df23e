"""Schedules survive a crash mid-tick (issue 20 item 5): a real Celery worker whose tick process
ends (``os._exit``, through the tick's test-only fault hook ``RUNOUT_TEST_TICK_FAULT``) just
after it claimed a fire's marker, beat, a real API and Redis."""

from __future__ import annotations

import copy
import json
import sys
import time
import uuid

import httpx
import pytest
import redis
import svc_rasters as R
from conftest import KEYS, start_api
from svc_procs import Proc, Workers

from worker.store import JobStore

pytestmark = [pytest.mark.service, pytest.mark.slow]  # ~40 s on a loaded 2-core machine


def test_a_worker_killed_between_the_marker_and_the_ensemble_loses_no_fire(service_env, tmp_path):
    """The first tick that claims the schedule's first fire (N0) ends its process before it
    moves ``next_run`` on or makes the ensemble. Before: the schedule never fired again
    (``next_run`` frozen at N0, ``fired`` 0). Now: the next ticks move it on and fire later
    times; the sweep, RUNOUT_STALE_AFTER_S (4 s) after the claim, makes N0's ensemble, exactly
    one; ``next_run`` is past N0."""
    store_dir, logs, fault = tmp_path / "store", tmp_path / "logs", tmp_path / "fault"
    logs.mkdir()
    queue = f"runout-crash-{uuid.uuid4().hex[:8]}"
    env = dict(service_env, RUNOUT_JOB_STORE=str(store_dir), RUNOUT_QUEUE=queue,
               RUNOUT_TEST_TICK_FAULT=f"claimed:{fault}")
    workers = Workers(env, logs)
    api = beat = None
    try:
        workers.start("crash1")
        workers.wait_warm("crash1")
        url, api = start_api(env, logs)
        d = tmp_path / "inputs"
        d.mkdir()
        files = {"dtm": ("dtm.tif", R.write_dtm(d / "dtm.tif").read_bytes(), "image/tiff"),
                 "release": ("release.tif", R.write_release(d / "release.tif").read_bytes(), "image/tiff")}
        with httpx.Client(base_url=url, headers={"X-API-Key": KEYS["north"]}, timeout=30) as c:
            scn = copy.deepcopy(R.SCENARIO)
            r = c.post("/v1/jobs", files=files, data={"scenario": json.dumps(scn)})
            assert r.status_code == 202, r.text
            base = r.json()["id"]
            t0 = time.time()
            while c.get(f"/v1/jobs/{base}").json()["status"] != "successful" and time.time() - t0 < 120:
                time.sleep(0.3)
            fault.touch()
            r = c.post("/v1/schedules", json={"cron": "* * * * * */4", "name": "crash mid-tick",
                                              "ensemble": {"base_job": base, "sweeps": {"model.rheology.xi": [700.0]}}})
            assert r.status_code == 201, r.text
            sid, n0 = r.json()["id"], r.json()["next_run"]
            beat = Proc("beat", [sys.executable, "-m", "celery", "-A", "worker.app", "beat", "--loglevel", "info",
                                 "--schedule", str(logs / "beat-schedule")], env, logs)
            store = JobStore(store_dir)

            def fires() -> dict[str, list[str]]:
                out: dict[str, list[str]] = {}
                for e in store.all_records("ensembles"):
                    if str(e.get("fire_key", "")).startswith(sid + "@"):
                        out.setdefault(e["fire_key"].split("@", 1)[1], []).append(e["id"])
                return out

            t0 = time.time()
            while time.time() - t0 < 120:
                f, s = fires(), c.get(f"/v1/schedules/{sid}").json()
                # the tick makes the ensemble, then records the fire in the schedule:
                # wait for both, or a read between the two sees the old count
                if (not fault.exists() and n0 in f and any(t > n0 for t in f)
                        and s["next_run"] > n0 and s["fired"] >= 2):
                    break
                time.sleep(0.5)
            c.delete(f"/v1/schedules/{sid}")
            tail = workers.procs["crash1"].tail(20000)
            assert not fault.exists(), f"the fault hook never fired: {s}\n{tail}"
            assert "exitcode 70" in tail, tail  # the tick's process did end there
            assert f.get(n0) and len(f[n0]) == 1, (n0, f, s, tail)  # the claimed fire: made once, by the sweep
            assert any(t > n0 for t in f), (n0, f, s)  # and the schedule fires at its next times
            assert s["next_run"] > n0 and s["fired"] >= 2 and s["last_error"] is None, s
            assert "fired late" in tail, tail
    finally:
        if beat is not None:
            beat.stop()
        if api is not None:
            api.stop()
        workers.stop_all()
        redis.Redis.from_url(service_env["RUNOUT_REDIS_URL"]).delete(queue)
