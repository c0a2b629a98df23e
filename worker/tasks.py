"""Celery tasks. Each takes an id, reads the job from the store, and is idempotent.

Delivery is at least once: ``acks_late`` with ``reject_on_worker_lost`` (a worker killed in the
middle of a job leaves the message unacknowledged; Redis delivers it again after the visibility
timeout), ``prefetch_multiplier = 1``; the store is the record of the jobs and every worker runs
the re-queue sweep (``worker.sweep``) at start and every ``RUNOUT_SWEEP_S``, which also covers a
Redis restart that lost the queue. Domain errors fail the job without retry; ``OSError`` is
retried with backoff (``RUNOUT_IO_RETRIES``, ``worker.retry.backoff_s``); a job missing from the worker's store is retried
(``RUNOUT_MISSING_RETRIES``), then left to the sweep of a worker that sees it.
"""

from __future__ import annotations

import logging
import os
import time
from typing import Any

from celery.signals import worker_init, worker_process_init, worker_ready, worker_shutdown
from celery.worker.control import inspect_command

from worker.app import TASK_AGGREGATE, TASK_RUN_JOB, TASK_RUN_MEMBER, TASK_TICK, app, settings_of
from worker.retry import backoff_s
from worker.store import JobStore

log = logging.getLogger("runout.worker")
_sweeper: dict[str, Any] = {}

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


@worker_init.connect
def _check_settings(sender: Any = None, **_: Any) -> None:
    """Refuse to start on settings that break delivery (``Settings.check_startup``), and say
    which job store this worker sees."""
    from worker.settings import no_network

    no_network()
    s = settings_of(sender.app if sender is not None and hasattr(sender, "app") else app)
    try:
        s.check_startup()
    except ValueError as e:
        log.critical("%s", e)
        raise SystemExit(f"runout worker: {e}") from None
    store = JobStore(s.job_store)
    if store.store_id() is None:
        log.warning("RUNOUT_JOB_STORE = %s holds no job store yet (no .store-id); making one: if the API uses "
                    "another folder, /readyz lists this worker as seeing another store", store.root)
    store.ensure()
    log.info("job store %s, id %s", store.root, store.store_id())


@inspect_command()
def runout_store(state: Any) -> dict:
    """Remote control: the id of the job store this worker sees (``/readyz`` compares them)."""
    s = settings_of(state.consumer.app)
    store = JobStore(s.job_store)
    return {"store_id": store.store_id(), "job_store": str(store.root)}


@worker_ready.connect
def _start_sweeper(sender: Any = None, **_: Any) -> None:
    """Sweep the store at start and every RUNOUT_SWEEP_S, on a thread of the main process."""
    import threading

    celery_app = sender.app if sender is not None else app
    s = settings_of(celery_app)
    stop = threading.Event()

    def loop() -> None:
        from worker.dispatch import CeleryDispatcher
        from worker.sweep import sweep

        d = CeleryDispatcher(celery_app, s.queue)
        store = JobStore(s.job_store)
        while True:
            try:
                done = sweep(store, d, d.live_task_ids(), s)
                if any(done.values()):
                    log.warning("sweep: %s", done)
            except Exception as e:  # Redis down: the next pass tries again
                log.warning("sweep skipped: %s: %s", type(e).__name__, e)
            if stop.wait(s.sweep_s):
                return

    t = threading.Thread(target=loop, name="runout-sweep", daemon=True)
    _sweeper.update(stop=stop, thread=t)
    t.start()


@worker_shutdown.connect
def _stop_sweeper(**_: Any) -> None:
    if "stop" in _sweeper:
        _sweeper["stop"].set()


def _run(task: Any, job_id: str) -> dict:
    from worker.execute import JobMissing, execute_job, mark_failed

    s = settings_of(task.app)
    store = JobStore(s.job_store)

    def on_progress(fraction: float, sim_time: float, info: dict) -> None:
        if task.request.id and not task.request.called_directly:
            task.update_state(state="PROGRESS", meta={"job": job_id, "progress": fraction, "sim_time_s": sim_time})

    try:
        return execute_job(store, job_id, worker=task.request.hostname or "", max_attempts=s.max_attempts,
                           on_progress=on_progress, heartbeat_s=s.heartbeat_s, stale_after_s=s.stale_after)
    except JobMissing as e:
        if task.request.retries < s.missing_retries:
            log.warning("job %s: not in this worker's store %s, retry %d of %d", job_id, store.root,
                        task.request.retries + 1, s.missing_retries)
            raise task.retry(exc=e, countdown=backoff_s(task.request.retries)) from e
        log.error("job %s: not in this worker's job store %s (RUNOUT_JOB_STORE, store id %s) after %d retries; "
                  "left to the sweep of a worker that sees it", job_id, store.root, store.store_id(),
                  s.missing_retries)
        return {"job": job_id, "status": "missing"}
    except OSError as e:
        if task.request.retries < s.io_retries:
            log.warning("job %s: I/O error, retry %d: %s", job_id, task.request.retries + 1, e)
            raise task.retry(exc=e, countdown=backoff_s(task.request.retries)) from e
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
            raise self.retry(exc=e, countdown=backoff_s(self.request.retries)) from e
        raise


@app.task(name=TASK_TICK, bind=True, ignore_result=True)
def tick_schedules(self: Any) -> list[str]:
    """Fire the due schedules kept in the job store (sent by beat every RUNOUT_BEAT_TICK_S)."""
    from worker.dispatch import CeleryDispatcher
    from worker.schedules import FileScheduleStore, tick

    s = settings_of(self.app)
    store = JobStore(s.job_store)
    return tick(store, FileScheduleStore(store.root), CeleryDispatcher(self.app, s.queue), s)
