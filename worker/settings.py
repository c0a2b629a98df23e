"""Settings shared by the API, the workers and beat (pydantic-settings, env prefix ``RUNOUT_``).

Nothing is read at import time: call :func:`get_settings` (or build ``Settings(...)``) where the
process starts (``create_app``, the Celery app's lazy configuration, the CLI).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Configuration of the service. Every field is read from ``RUNOUT_<NAME>``."""

    model_config = SettingsConfigDict(env_prefix="RUNOUT_", extra="ignore")

    redis_url: str = Field("redis://127.0.0.1:6379/0", description="Broker, result backend and schedule store.")
    job_store: Path = Field(Path("./jobs"), description="Shared folder of job inputs and outputs.")
    api_keys: str | None = Field(
        None,
        description="`office=key` pairs separated by commas, or `@path` to a file of `office sha256(key)` lines. "
        "None: every request is refused.",
    )
    max_upload_mb: float = Field(200.0, gt=0, description="Largest request body (MB); 413 above.")
    max_cells: int = Field(4_000_000, gt=0, description="Largest DTM (rows x columns); 413 above.")
    max_particles: int = Field(200_000, gt=0, description="Most particles of one run; 422 above.")
    max_end_time_s: float = Field(3600.0, gt=0, description="Longest simulated end time (s); 422 above.")
    max_members: int = Field(200, gt=0, description="Most members of one ensemble; 422 above.")
    max_run_s: float = Field(6 * 3600.0, gt=0, description="Longest wall time a run may take (s); hard task time limit.")
    visibility_timeout_s: float | None = Field(
        None,
        gt=0,
        description="Seconds after which a task that a lost worker had taken is delivered again. "
        "Default: max_run_s + 10 min (it must exceed the longest run).",
    )
    restore_interval_s: float = Field(10.0, gt=0, description="How often workers look for tasks of lost workers (s).")
    beat_tick_s: float = Field(30.0, gt=0, description="Interval of beat's tick that fires due schedules (s).")
    max_attempts: int = Field(3, gt=0, description="A job whose worker died this many times is failed.")
    io_retries: int = Field(3, ge=0, description="Retries of a job after an I/O error (OSError).")
    local_workers: int = Field(1, gt=0, description="`serve --local`: threads that run jobs in-process.")
    queue: str = Field("runout", description="Celery queue of the jobs.")
    local: bool = Field(False, description="Run jobs in-process on threads, without Redis (`serve --local`).")
    warmup: bool = Field(True, description="Compile the engine's kernels (engine.warmup) when a worker process starts, "
                         "before it takes a job; `RUNOUT_WARMUP=0` skips it (the first job then compiles them).")
    warmup_timeout_s: float = Field(
        900.0, gt=0,
        description="How long a starting worker process may take to warm up (s) before Celery replaces it; "
        "a first start with an empty Numba cache compiles every kernel.")

    @property
    def visibility_timeout(self) -> float:
        if self.visibility_timeout_s is not None:
            return self.visibility_timeout_s
        return self.max_run_s + 600.0


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings from the environment, built on first use."""
    return Settings()
