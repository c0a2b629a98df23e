"""Run one job of the store through the engine: the task function of Celery and of ``--local``.

``execute_job`` is idempotent: a job already successful is not run again, a dismissed one is
skipped, and two deliveries of the same job (a worker lost, the task delivered again) leave one
``outputs/`` folder. The engine writes into ``<job>/.work-<token>/outputs`` (itself atomically);
the finished folder is renamed to ``<job>/outputs``. Domain errors (``RunoutError``) fail the job
and are never retried; ``OSError`` propagates so the caller can retry.
"""

from __future__ import annotations

import logging
import os
import threading
import time
import traceback
import uuid
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

from worker import jobs
from worker.jobs import DISMISSED, SUCCESSFUL, TERMINAL, JobRecord, Reason, now_iso
from worker.store import JobStore, remove_tree

log = logging.getLogger("runout.worker")

# summary.json keys copied into the job record
SUMMARY_KEYS = (
    "runout_m", "front_x_max", "max_depth_m", "max_speed_ms", "volume_initial_m3", "volume_final_m3",
    "mass_balance_error", "n_particles", "n_steps", "wall_s", "sim_time_s", "stopped_at_s",
)


def _seconds_between(a: str | None, b: str | None) -> float | None:
    if not a or not b:
        return None
    pa = datetime.fromisoformat(a.replace("Z", "+00:00"))
    pb = datetime.fromisoformat(b.replace("Z", "+00:00"))
    return round((pb - pa).total_seconds(), 3)


def result_of(rec: dict) -> dict:
    return {"job": rec["id"], "status": rec["status"]}


def mark_failed(store: JobStore, job_id: str, message: str, field: str | None = None,
                type_: str = "internal_error") -> dict:
    """Fail the job unless it finished (``worker.jobs.fail``); its attempts' folders are removed."""
    rec, _ = store.change_job(job_id, lambda r: jobs.fail(r, message, field=field, type_=type_))
    store.clean_work(job_id)
    return result_of(rec)


class Heartbeat:
    """Touches the job's heartbeat file every ``interval`` seconds on a thread while a job runs,
    so the sweep (``worker.sweep``) can tell a running job from one whose worker died."""

    def __init__(self, store: JobStore, job_id: str, interval: float):
        self.store, self.job_id, self.interval = store, job_id, interval
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, name=f"heartbeat-{job_id[:8]}", daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                self.store.heartbeat(self.job_id)
            except OSError as e:  # the store is briefly unreachable: try again next time
                log.warning("job %s: heartbeat failed: %s", self.job_id, e)

    def __enter__(self) -> Heartbeat:
        self.store.heartbeat(self.job_id)
        self._t.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._t.join(timeout=5)


class JobMissing(LookupError):
    """The task's job is not in this worker's store (a wrong RUNOUT_JOB_STORE, or a lagging share)."""


def execute_job(store: JobStore, job_id: str, worker: str = "", max_attempts: int = 3,
                on_progress: Callable[[float, float, dict], None] | None = None,
                heartbeat_s: float = 10.0, stale_after_s: float = 35.0) -> dict:
    """Run job ``job_id`` to a terminal state; returns ``{"job": id, "status": state}``.

    Raises ``JobMissing`` when the store has no such job (the caller retries the task). A job
    that another attempt is running, with a heartbeat younger than ``stale_after_s``, is left
    to it (``{"status": "running"}``): a task delivered twice runs once."""
    rec = store.read_job(job_id)
    if rec is None:
        raise JobMissing(f"job {job_id} is not in the job store {store.root}")
    job_dir = store.job_dir(job_id)
    if rec["status"] == SUCCESSFUL and (job_dir / "outputs").is_dir():
        return result_of(rec)
    if rec["status"] in TERMINAL:
        return result_of(rec)

    token = uuid.uuid4().hex[:12]
    rec, claimed = store.change_job(job_id, lambda r: jobs.claim(
        r, token=token, worker=worker or f"pid-{os.getpid()}", max_attempts=max_attempts, heartbeat=time.time(),
        alive=lambda cur: store.heartbeat_age(job_id, cur) < stale_after_s))
    if claimed is jobs.Claim.OVER:
        return mark_failed(store, job_id, f"the job's worker was lost {max_attempts} times; giving up",
                           type_="worker_lost")
    if claimed is not jobs.Claim.CLAIMED:
        return result_of(rec)

    from engine import api
    from engine.config import load_scenario
    from engine.errors import RunoutError

    last = [0.0]

    def progress(fraction: float, sim_time: float, info: dict | None = None) -> None:
        t = time.monotonic()
        if t - last[0] >= 0.25 or fraction >= 1.0:
            last[0] = t
            _, stop = store.change_job(job_id, lambda r: _record_progress(r, token, fraction, sim_time))
        else:
            cur = store.read_job(job_id) or {}
            stop = cur.get("status") in TERMINAL or cur.get("attempt_token") != token
        if stop:
            raise api.Cancelled("job dismissed or taken over by another attempt")
        if on_progress is not None:
            try:
                on_progress(fraction, sim_time, info or {})
            except Exception as e:  # progress to the broker is best effort: never fail the job for it
                log.debug("job %s: progress report failed: %s", job_id, e)

    work = job_dir / f".work-{token}"
    out = work / "outputs"
    t0 = time.monotonic()
    try:
        work.mkdir()
        scn = load_scenario(store.job_scenario(job_id), base_dir=job_dir)
        with Heartbeat(store, job_id, heartbeat_s):
            summary = api.run(scn, job_dir, out, progress=progress)
    except api.Cancelled:
        remove_tree(work)
        cur = store.read_job(job_id) or rec
        log.info("job %s: stopped (%s)", job_id, cur.get("status"))
        return {"job": job_id, "status": cur.get("status", DISMISSED)}
    except RunoutError as e:
        remove_tree(work)
        log.info("job %s: failed: %s", job_id, e)
        return mark_failed(store, job_id, e.message, field=e.field, type_=type(e).__name__)
    except OSError as e:
        remove_tree(work)
        io_msg = f"I/O error, to be retried: {e}"

        cur, _ = store.change_job(job_id, lambda r: jobs.release(r, token, io_msg))
        if cur["status"] in TERMINAL:
            return result_of(cur)
        raise
    except Exception as e:  # a bug: fail the job, never loop on it
        remove_tree(work)
        if type(e).__name__ == "SoftTimeLimitExceeded":  # Celery's soft limit (RUNOUT_MAX_RUN_S)
            return mark_failed(store, job_id, "the run exceeded the wall-time limit RUNOUT_MAX_RUN_S",
                               type_="time_limit")
        log.error("job %s: internal error\n%s", job_id, traceback.format_exc())
        return mark_failed(store, job_id, f"internal error: {type(e).__name__}: {e}")

    run_s = time.monotonic() - t0

    rec, _ = store.change_job(job_id, lambda r: _finish(r, job_dir / "outputs", out, summary, run_s))
    store.clean_work(job_id)
    log.info("job %s: %s in %.2f s", job_id, rec["status"], run_s)
    return result_of(rec)


def _record_progress(r: JobRecord, token: str, fraction: float, sim_time: float) -> bool:
    """Record the attempt ``token``'s progress; True when it should stop (the job was dismissed,
    finished or taken over by another attempt), and then nothing is recorded."""
    if r.status in TERMINAL or r.get("attempt_token") != token:
        return True
    r.set(progress=round(max(0.0, min(1.0, float(fraction))), 4), sim_time_s=round(float(sim_time), 4))
    return False


def _finish(r: JobRecord, final: Path, out: Path, summary: dict, run_s: float) -> bool:
    """Publish the attempt's ``out`` folder as the job's ``final`` outputs and mark it successful
    (``Reason.FINISH``); False when the job was dismissed, failed or finished meanwhile."""
    if not jobs.allowed(r.status, Reason.FINISH):
        return False
    if not final.exists():
        os.rename(out, final)
    r.transition(
        Reason.FINISH, finished=now_iso(), progress=1.0, sim_time_s=summary.get("sim_time_s", r.get("sim_time_s")),
        message="finished", model=summary.get("model"),
        summary={k: summary.get(k) for k in SUMMARY_KEYS if k in summary}, error=None,
        timings={"queued_s": _seconds_between(r.get("created"), r.get("started")), "run_s": round(run_s, 3),
                 "engine_wall_s": summary.get("wall_s")})
    return True


def dismiss_job(store: JobStore, job_id: str, message: str = "dismissed by request") -> dict[str, Any]:
    """Mark a job dismissed unless it already finished; a running attempt stops at its next progress call."""
    rec, _ = store.change_job(job_id, lambda r: jobs.dismiss(r, message))
    return rec
