"""Fixtures of the service tests: a real Redis, real Celery worker processes, a real uvicorn.

Everything runs against Redis DB 15 (or RUNOUT_TEST_REDIS_DB; flushed at the start) and a temporary job
store; tests/service/test_reliability.py starts its own Redis server for the restart test.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from svc_procs import ROOT, Proc, Workers

# DB 15 unless RUNOUT_TEST_REDIS_DB names another (two checkouts testing at once on one Redis)
REDIS_URL = f"redis://127.0.0.1:6379/{int(os.environ.get('RUNOUT_TEST_REDIS_DB', '15'))}"
KEYS = {"north": "key-north-0123", "south": "key-south-4567"}
MAX_RUN_S = 300


def _redis_ping() -> bool:
    import redis

    try:
        return bool(redis.Redis.from_url(REDIS_URL, socket_connect_timeout=1).ping())
    except Exception:
        return False


@pytest.fixture(scope="session")
def redis_server():
    """Make sure Redis answers on 127.0.0.1:6379 (start one if not), then flush the test DB."""
    if not _redis_ping():
        if shutil.which("redis-server") is None:
            pytest.skip("no Redis and no redis-server to start")
        subprocess.run(["redis-server", "--daemonize", "yes", "--bind", "127.0.0.1", "--port", "6379",
                        "--save", "", "--appendonly", "no"], check=True)
        for _ in range(50):
            if _redis_ping():
                break
            time.sleep(0.1)
    import redis

    redis.Redis.from_url(REDIS_URL).flushdb()
    return REDIS_URL


@pytest.fixture(scope="session")
def store_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("jobstore")


@pytest.fixture(scope="session")
def service_env(redis_server, store_dir) -> dict[str, str]:
    env = dict(os.environ)
    env.update({
        "RUNOUT_REDIS_URL": redis_server,
        "RUNOUT_JOB_STORE": str(store_dir),
        "RUNOUT_API_KEYS": ",".join(f"{o}={k}" for o, k in KEYS.items()),
        "RUNOUT_MAX_RUN_S": str(MAX_RUN_S),  # visibility timeout: its default, MAX_RUN_S + 600 s
        "RUNOUT_RESTORE_INTERVAL_S": "1",
        # a lost worker's job is re-queued by the sweep within seconds (heartbeat stale after 4 s)
        "RUNOUT_HEARTBEAT_S": "1",
        "RUNOUT_STALE_AFTER_S": "4",
        "RUNOUT_SWEEP_S": "1",
        "RUNOUT_REQUEUE_GRACE_S": "3",
        "RUNOUT_MIN_SCHEDULE_INTERVAL_S": "1",
        "RUNOUT_RATE_LIMIT": "0",
        "RUNOUT_BEAT_TICK_S": "1",
        "RUNOUT_MAX_END_TIME_S": "600",
        "RUNOUT_MAX_PARTICLES": "5000",
        "RUNOUT_MAX_CELLS": "100000",
        "RUNOUT_MAX_UPLOAD_MB": "5",
        "NUMBA_NUM_THREADS": "1",
        "PYTHONPATH": str(ROOT) + os.pathsep + env.get("PYTHONPATH", ""),
    })
    return env


@pytest.fixture(scope="session")
def workers(service_env, tmp_path_factory):
    w = Workers(service_env, tmp_path_factory.mktemp("logs"))
    w.start("w1")
    yield w
    w.stop_all()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_api(env: dict, log_dir: Path) -> tuple[str, Proc]:
    """A real uvicorn serving ``create_app`` from ``env``; (base URL, process)."""
    port = _free_port()
    args = [sys.executable, "-m", "uvicorn", "--factory", "service.app:app_from_env", "--host", "127.0.0.1",
            "--port", str(port), "--log-level", "warning"]
    p = Proc("uvicorn", args, env, log_dir)
    url = f"http://127.0.0.1:{port}"
    for _ in range(300):
        if not p.alive():
            raise RuntimeError(f"uvicorn died:\n{p.tail()}")
        try:
            if httpx.get(url + "/healthz", timeout=0.5).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.1)
    return url, p


@pytest.fixture(scope="session")
def server_proc(service_env, workers, tmp_path_factory):
    url, p = start_api(service_env, tmp_path_factory.mktemp("apilogs"))
    yield url, p
    p.stop()


@pytest.fixture(scope="session")
def server(server_proc):
    return server_proc[0]


@pytest.fixture(scope="session")
def api(server):
    with httpx.Client(base_url=server, headers={"Authorization": f"Bearer {KEYS['north']}"}, timeout=30) as c:
        yield c


@pytest.fixture(scope="session")
def api_south(server):
    with httpx.Client(base_url=server, headers={"X-API-Key": KEYS["south"]}, timeout=30) as c:
        yield c
