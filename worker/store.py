"""The job store: a directory tree shared by the API and every worker.

Layout under ``RUNOUT_JOB_STORE``::

    jobs/<job id>/job.json          state record (written atomically: temp file, then rename)
    jobs/<job id>/scenario.json     the submitted scenario with the input paths set
    jobs/<job id>/inputs/           dtm.tif, release.tif | release.geojson, permeable.tif, erodible.tif
    jobs/<job id>/outputs/          the engine's products (appear at once, by rename)
    ensembles/<id>/ensemble.json    ensemble record; ensembles/<id>/outputs/ the aggregate rasters
    tmp/<host>-<pid>-<uuid>/        staging of uploads (same file system, so publishing is a rename)
    schedules/<id>.json             schedules (``worker.schedules.FileScheduleStore``)
    .store-id                       a random id made once: the API and the workers compare theirs
    jobs/<job id>/.heartbeat        touched every ``RUNOUT_HEARTBEAT_S`` by the worker running the job

The store, not Redis, is the record of every job: a job is ``accepted`` here before its task is
queued, and ``worker.sweep`` re-queues jobs whose task or worker was lost.

Read-modify-write of a record holds an exclusive ``flock`` on a lock file next to it, so the
API (cancel) and a worker (progress) never lose each other's update. A record's ``status``
changes only through ``change_job`` / ``change_ensemble`` and the transition table of
``worker/jobs.py``.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
import shutil
import socket
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

from worker.jobs import ACCEPTED, EnsembleRecord, JobRecord, Record, check_change, now_iso

T = TypeVar("T")
R = TypeVar("R", bound=Record)

_ID = re.compile(r"^[0-9a-f]{8,64}$")

Stored = dict[str, Any]  # a record as read from its JSON file


def is_id(value: str) -> bool:
    """True for a well-formed job/ensemble/schedule id (lower-case hex)."""
    return bool(_ID.match(value))


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to ``path`` through a temp file in the same folder and a rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1, sort_keys=True, default=str)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def read_json(path: Path) -> Any | None:
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        return None


def remove_tree(path: Path) -> None:
    """Remove a folder without leaving it half there: rename it aside first, then delete."""
    if not path.exists():
        return
    trash = path.with_name(f".trash-{path.name}-{uuid.uuid4().hex[:8]}")
    try:
        os.rename(path, trash)
    except FileNotFoundError:
        return
    shutil.rmtree(trash, ignore_errors=True)


class JobStore:
    """Jobs and ensembles as folders with a JSON record each."""

    JOB_FILE = "job.json"
    ENSEMBLE_FILE = "ensemble.json"

    def __init__(self, root: Path | str):
        self.root = Path(root).resolve()
        self.jobs = self.root / "jobs"
        self.ensembles = self.root / "ensembles"
        self.staging = self.root / "tmp"

    STORE_ID = ".store-id"

    def ensure(self) -> JobStore:
        for d in (self.jobs, self.ensembles, self.staging):
            d.mkdir(parents=True, exist_ok=True)
        marker = self.root / self.STORE_ID
        if not marker.exists():
            try:  # the first process to make the store names it; O_EXCL keeps a single id
                fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
                with os.fdopen(fd, "w") as f:
                    f.write(uuid.uuid4().hex + "\n")
            except FileExistsError:
                pass
        return self

    def store_id(self) -> str | None:
        """The id in ``.store-id`` (None: not a job store yet)."""
        try:
            return (self.root / self.STORE_ID).read_text().strip() or None
        except OSError:
            return None

    # ------------------------------------------------------------------ paths
    def job_dir(self, job_id: str) -> Path:
        if not is_id(job_id):
            raise KeyError(job_id)
        return self.jobs / job_id

    def ensemble_dir(self, ens_id: str) -> Path:
        if not is_id(ens_id):
            raise KeyError(ens_id)
        return self.ensembles / ens_id

    # ------------------------------------------------------------------ staging
    def new_staging(self) -> Path:
        """A fresh staging folder, named ``<host>-<pid>-<uuid>`` so a sweep can tell a dead owner."""
        self.ensure()
        d = self.staging / f"{_host()}-{os.getpid()}-{uuid.uuid4().hex}"
        d.mkdir()
        return d

    def publish(self, staging: Path, target: Path) -> bool:
        """Move a complete staging folder to its final place; False if the target exists."""
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.rename(staging, target)
        except OSError:
            if target.exists():
                return False
            raise
        return True

    def sweep_staging(self, older_than_s: float = 3600.0) -> list[str]:
        """Remove staging folders a crashed process left behind: at once when their owner
        (``<host>-<pid>-...`` on this host) is dead, else once older than ``older_than_s``."""
        removed: list[str] = []
        if not self.staging.exists():
            return removed
        limit = time.time() - older_than_s
        host = _host()
        for d in self.staging.iterdir():
            try:
                dead = False
                parts = d.name.rsplit("-", 2)
                if len(parts) == 3 and parts[0] == host and parts[1].isdigit():
                    dead = not _pid_alive(int(parts[1]))
                if dead or d.stat().st_mtime < limit:
                    shutil.rmtree(d, ignore_errors=True)
                    removed.append(d.name)
            except FileNotFoundError:
                pass
        return removed

    # ------------------------------------------------------------------ heartbeats
    def heartbeat(self, job_id: str) -> None:
        """Touch the job's heartbeat file (the worker running it, every RUNOUT_HEARTBEAT_S)."""
        path = self.job_dir(job_id) / ".heartbeat"
        try:
            os.utime(path)
        except FileNotFoundError:
            path.touch()

    def heartbeat_age(self, job_id: str, rec: Stored | JobRecord | None = None) -> float:
        """Seconds since the running attempt last showed life (heartbeat file or claim)."""
        times = []
        try:
            times.append((self.job_dir(job_id) / ".heartbeat").stat().st_mtime)
        except FileNotFoundError:
            pass
        beat = rec.get("heartbeat") if rec is not None else None
        if isinstance(beat, (int, float)):
            times.append(float(beat))
        return time.time() - max(times) if times else float("inf")

    # ------------------------------------------------------------------ records
    @contextmanager
    def _locked(self, folder: Path) -> Iterator[None]:
        fd = os.open(folder / ".lock", os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def _update(self, folder: Path, name: str, fn: Callable[[Stored], Stored | None]) -> Stored:
        """Read-modify-write of a record under its lock; ``fn`` may not change the status
        (status changes go through ``_change`` and ``worker.jobs``'s table)."""
        if not (folder / name).exists():
            raise KeyError(folder.name)
        with self._locked(folder):
            rec = read_json(folder / name)
            if rec is None:
                raise KeyError(folder.name)
            before = rec.get("status")
            new = fn(rec)
            if new is not None:
                rec = new
            if rec.get("status") != before:
                raise ValueError(f"{folder.name}: the status goes from {before!r} to {rec.get('status')!r} outside "
                                 "worker.jobs (change_job / change_ensemble)")
            rec["updated"] = now_iso()
            write_json_atomic(folder / name, rec)
            return rec

    def _change(self, folder: Path, name: str, kind: type[R], fn: Callable[[R], T]) -> tuple[Stored, T]:
        """Read-modify-write of a record under its lock, typed: ``fn`` gets the record as ``kind``
        (``worker.jobs``), changes it (its status only by ``transition``) and returns a result;
        returns (the record as written, that result)."""
        if not (folder / name).exists():
            raise KeyError(folder.name)
        with self._locked(folder):
            raw = read_json(folder / name)
            if raw is None:
                raise KeyError(folder.name)
            rec = kind.from_dict(raw)
            result = fn(rec)
            out = rec.to_dict()
            check_change(raw.get("status"), out["status"])
            out["updated"] = now_iso()
            write_json_atomic(folder / name, out)
            return out, result

    def read_job(self, job_id: str) -> Stored | None:
        try:
            return read_json(self.job_dir(job_id) / self.JOB_FILE)
        except KeyError:
            return None

    def update_job(self, job_id: str, fn: Callable[[Stored], Stored | None]) -> Stored:
        return self._update(self.job_dir(job_id), self.JOB_FILE, fn)

    def change_job(self, job_id: str, fn: Callable[[JobRecord], T]) -> tuple[Stored, T]:
        """Change a job's record under its lock (``_change``); status changes by ``worker.jobs``."""
        return self._change(self.job_dir(job_id), self.JOB_FILE, JobRecord, fn)

    def read_ensemble(self, ens_id: str) -> Stored | None:
        try:
            return read_json(self.ensemble_dir(ens_id) / self.ENSEMBLE_FILE)
        except KeyError:
            return None

    def update_ensemble(self, ens_id: str, fn: Callable[[Stored], Stored | None]) -> Stored:
        return self._update(self.ensemble_dir(ens_id), self.ENSEMBLE_FILE, fn)

    def change_ensemble(self, ens_id: str, fn: Callable[[EnsembleRecord], T]) -> tuple[Stored, T]:
        """Change an ensemble's record under its lock (``_change``); status changes by ``worker.jobs``."""
        return self._change(self.ensemble_dir(ens_id), self.ENSEMBLE_FILE, EnsembleRecord, fn)

    def _list(self, folder: Path, name: str, office: str) -> list[Stored]:
        out: list[Stored] = []
        if not folder.exists():
            return out
        for d in folder.iterdir():
            if d.name.startswith("."):
                continue
            rec = read_json(d / name)
            if rec is not None and rec.get("office") == office:
                out.append(rec)
        out.sort(key=lambda r: (r.get("created", ""), r.get("id", "")), reverse=True)
        return out

    def all_records(self, kind: str = "jobs") -> Iterator[Stored]:
        """Every job (``kind = "jobs"``) or ensemble record of every office (the sweep)."""
        folder, name = (self.jobs, self.JOB_FILE) if kind == "jobs" else (self.ensembles, self.ENSEMBLE_FILE)
        if not folder.exists():
            return
        for d in folder.iterdir():
            if d.name.startswith("."):
                continue
            try:
                rec = read_json(d / name)
            except (OSError, ValueError):
                continue
            if rec is not None:
                yield rec

    def list_jobs(self, office: str) -> list[Stored]:
        return self._list(self.jobs, self.JOB_FILE, office)

    def list_ensembles(self, office: str) -> list[Stored]:
        return self._list(self.ensembles, self.ENSEMBLE_FILE, office)

    # ------------------------------------------------------------------ scenario of a job
    def job_scenario(self, job_id: str) -> dict:
        data = read_json(self.job_dir(job_id) / "scenario.json")
        if data is None:
            raise KeyError(job_id)
        return data

    def clean_work(self, job_id: str, keep: str | None = None) -> None:
        """Remove the temporary folders of a job's attempts (all but ``keep``)."""
        d = self.job_dir(job_id)
        if not d.exists():
            return
        for p in d.iterdir():
            if p.name.startswith((".work-", ".trash-")) and p.name != keep:
                shutil.rmtree(p, ignore_errors=True)


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname())[:64] or "host"


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def new_job_record(job_id: str, office: str, run_id: str, inputs: dict[str, dict],
                   task_id: str, **extra: Any) -> Stored:
    """The record of a freshly accepted job."""
    t = now_iso()
    rec: Stored = {
        "id": job_id,
        "office": office,
        "run_id": run_id,
        "status": ACCEPTED.value,
        "message": "queued",
        "progress": 0.0,
        "sim_time_s": 0.0,
        "created": t,
        "updated": t,
        "started": None,
        "finished": None,
        "attempts": 0,
        "task_id": task_id,
        "inputs": inputs,
        "model": None,
        "error": None,
        "timings": None,
        "ensemble": None,
    }
    rec.update(extra)
    return rec


def run_id_of(canonical_scenario: str, input_hashes: dict[str, str]) -> str:
    """Run id: sha256 of the canonical scenario and of every input file's bytes (by role)."""
    h = hashlib.sha256(canonical_scenario.encode("utf-8"))
    for role in sorted(input_hashes):
        h.update(f"\0{role}\0{input_hashes[role]}".encode())
    return h.hexdigest()


def scoped_id(*parts: str) -> str:
    """A 32-hex id derived from its parts (office-scoped job ids, ensemble and member ids)."""
    return hashlib.sha256("\0".join(parts).encode("utf-8")).hexdigest()[:32]
