"""Celery tasks. Each takes an id, reads the job from the store, and is idempotent.

Delivery is at least once: ``acks_late`` with ``reject_on_worker_lost`` (a worker killed in the
middle of a job leaves the message unacknowledged; Redis delivers it again after the visibility
timeout), ``prefetch_multiplier = 1``. Domain errors fail the job without retry; ``OSError`` is
retried with backoff (``RUNOUT_IO_RETRIES``).
"""

from __future__ import annotations

import logging
import os
import time
from typing import Any

from celery.signals import worker_process_init

from worker.app import TASK_AGGREGATE, TASK_RUN_JOB, TASK_RUN_MEMBER, TASK_TICK, app, settings_of
from worker.store import JobStore

log = logging.getLogger("runout.worker")

_OPTS: dict[str, Any] = {"bind": True, "acks_late": True, "reject_on_worker_lost": True, "max_retries": None}


@worker_process_init.connect
def _warm_up(**_: Any) -> None:
    """Load the engine and compile its kernels (or load them from Numba's cache) when a pool
    process starts, before it takes a job (``engine.warmup``); ``RUNOUT_WARMUP=0`` only imports."""
    t0 = time.perf_counter()
    try:
        import engine.api  # noqa: F401
    except Exception:  # the first job will report it
        log.exception("could not import the engine")
        return
    if not settings_of(app).warmup:
        log.info("engine imported in %.1f s (warm-up skipped: RUNOUT_WARMUP=0)", time.perf_counter() - t0)
        return
    try:
        from engine.warmup import warm_up

        warm_up()
    except Exception:  # a failed warm-up must not keep the worker from taking jobs
        log.exception("engine warm-up failed")
        return
    log.info("engine warm-up (pid %d): %.1f s", os.getpid(), time.perf_counter() - t0)


def _run(task: Any, job_id: str) -> dict:
    from worker.execute import execute_job, mark_failed

    s = settings_of(task.app)
    store = JobStore(s.job_store)

    def on_progress(fraction: float, sim_time: float, info: dict) -> None:
        if task.request.id and not task.request.called_directly:
            task.update_state(state="PROGRESS", meta={"job": job_id, "progress": fraction, "sim_time_s": sim_time})

    try:
        return execute_job(store, job_id, worker=task.request.hostname or "", max_attempts=s.max_attempts,
                           on_progress=on_progress)
    except OSError as e:
        if task.request.retries < s.io_retries:
            log.warning("job %s: I/O error, retry %d: %s", job_id, task.request.retries + 1, e)
            raise task.retry(exc=e, countdown=min(60, 2 ** task.request.retries)) from e
        return mark_failed(store, job_id, f"I/O error after {s.io_retries} retries: {e}", type_="io_error")


@app.task(name=TASK_RUN_JOB, **_OPTS)
def run_job(self: Any, job_id: str) -> dict:
    """Run one job of the store."""
    return _run(self, job_id)


@app.task(name=TASK_RUN_MEMBER, **_OPTS)
def run_member(self: Any, job_id: str) -> dict:
    """Run one ensemble member (a job of the store); never raises, so the chord always completes."""
    return _run(self, job_id)


@app.task(name=TASK_AGGREGATE, **_OPTS)
def aggregate(self: Any, ens_id: str) -> dict:
    """Exceedance-probability and percentile rasters over an ensemble's members."""
    from worker.aggregate import aggregate_ensemble

    s = settings_of(self.app)
    try:
        return aggregate_ensemble(JobStore(s.job_store), ens_id)
    except OSError as e:
        if self.request.retries < s.io_retries:
            raise self.retry(exc=e, countdown=min(60, 2 ** self.request.retries)) from e
        raise


@app.task(name=TASK_TICK, bind=True, ignore_result=True)
def tick_schedules(self: Any) -> list[str]:
    """Fire the due schedules kept in Redis (sent by beat every RUNOUT_BEAT_TICK_S)."""
    from worker.dispatch import CeleryDispatcher
    from worker.schedules import RedisScheduleStore, tick

    s = settings_of(self.app)
    return tick(JobStore(s.job_store), RedisScheduleStore(s.redis_url), CeleryDispatcher(self.app, s.queue), s)
