"""The Celery app (``celery -A worker.app worker``).

The module-level ``app`` is configured lazily: its configuration is built from
:func:`worker.settings.get_settings` the first time Celery needs it, not at import.
:func:`make_celery` builds a separately configured app (the API's client, the tests).
"""

from __future__ import annotations

from typing import Any

from celery import Celery

from worker.settings import Settings, get_settings

TASK_RUN_JOB = "runout.run_job"
TASK_RUN_MEMBER = "runout.run_member"
TASK_AGGREGATE = "runout.aggregate_ensemble"
TASK_TICK = "runout.tick_schedules"


def celery_config(settings: Settings) -> dict[str, Any]:
    """Celery configuration of the service: at-least-once delivery of long, idempotent tasks."""
    transport = {
        # A task taken by a worker that dies is delivered again after this many seconds;
        # it must exceed the longest allowed run, or a healthy run would be duplicated.
        "visibility_timeout": settings.visibility_timeout,
        "unacked_restore_interval": settings.restore_interval_s,
        "unacked_restore_throttle": 1,
    }
    return {
        "broker_url": settings.redis_url,
        "result_backend": settings.redis_url,
        "broker_transport_options": transport,
        "result_backend_transport_options": {"visibility_timeout": settings.visibility_timeout},
        "broker_connection_retry_on_startup": True,
        # a lost broker (Redis restarting) is waited for, never a reason to fail a job: the worker
        # reconnects with backoff, running jobs go on, results are stored once Redis is back
        "broker_connection_retry": True,
        "broker_connection_max_retries": None,
        "worker_cancel_long_running_tasks_on_connection_loss": False,
        "result_backend_always_retry": True,
        "result_backend_max_retries": 60,
        # a pool process that grew past the limit during a job is replaced after it
        "worker_max_memory_per_child": int(settings.worker_max_memory_mb * 1024),
        "task_acks_late": True,
        "task_reject_on_worker_lost": True,
        "worker_prefetch_multiplier": 1,
        "task_track_started": True,
        "task_serializer": "json",
        "result_serializer": "json",
        "accept_content": ["json"],
        "task_default_queue": settings.queue,
        "task_soft_time_limit": settings.max_run_s,  # raises in the task: the job fails cleanly
        "task_time_limit": settings.max_run_s + 60.0,
        "result_expires": 7 * 24 * 3600,
        # pool processes import the engine and compile its kernels (engine.warmup) when they start
        "worker_proc_alive_timeout": settings.warmup_timeout_s if settings.warmup else 30.0,
        "worker_hijack_root_logger": False,
        "worker_redirect_stdouts": False,
        "beat_scheduler": "celery.beat:Scheduler",  # in memory: the schedules live in Redis
        "beat_schedule": {
            "runout-tick": {"task": TASK_TICK, "schedule": settings.beat_tick_s},
        },
        "runout_settings": settings.model_dump(mode="json"),
    }


def make_celery(settings: Settings, include_tasks: bool = False) -> Celery:
    """A configured Celery app; the API uses one without tasks to queue them by name."""
    app = Celery("runout", include=["worker.tasks"] if include_tasks else [])
    app.conf.update(celery_config(settings))
    return app


app = Celery("runout", include=["worker.tasks"])
app.add_defaults(lambda: celery_config(get_settings()))


def settings_of(celery_app: Celery) -> Settings:
    """The settings a Celery app was configured with."""
    data = celery_app.conf.get("runout_settings")
    return Settings(**data) if data else get_settings()
