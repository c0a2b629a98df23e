"""Schedules: a cron expression and an ensemble spec, fired by a periodic tick.

Beat runs ``runout.tick_schedules`` every ``RUNOUT_BEAT_TICK_S``; the tick (in a worker) reads
the schedules from the job store (``schedules/<id>.json``, so they survive a Redis restart with
or without persistence) and fires every due one once: an ``O_EXCL`` marker file per (schedule,
fire time) makes concurrent ticks harmless. A missed fire (beat down) fires once, then the schedule
moves to its next time after now. Cron: 5 fields (minute hour day month weekday), or 6 with a
trailing seconds field (croniter's convention).
"""

from __future__ import annotations

import logging
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from croniter import croniter

from engine.errors import ScenarioError
from worker.jobs import now_iso
from worker.store import JobStore, read_json, write_json_atomic

if TYPE_CHECKING:
    from worker.dispatch import Dispatcher
    from worker.settings import Settings

log = logging.getLogger("runout.schedules")


def validate_cron(cron: str) -> None:
    n = len(cron.split())
    if n not in (5, 6) or not croniter.is_valid(cron):
        raise ScenarioError("not a valid cron expression (5 fields, or 6 with trailing seconds)", field="cron")


def shortest_interval(cron: str, fires: int = 100) -> float:
    """The shortest gap (s) between consecutive fires over the next ``fires`` fires."""
    try:
        it = croniter(cron, datetime.now(UTC))
        prev = it.get_next(datetime)
        gap = float("inf")
        for _ in range(fires):
            nxt = it.get_next(datetime)
            gap = min(gap, (nxt - prev).total_seconds())
            prev = nxt
    except Exception as e:  # croniter gives up on dates that never come (30 February)
        raise ScenarioError(f"the cron expression does not fire regularly ({type(e).__name__})", field="cron") from None
    return gap


def next_fire(cron: str, after: datetime) -> datetime:
    return croniter(cron, after).get_next(datetime)


def to_iso(t: datetime) -> str:
    return t.astimezone(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def from_iso(s: str) -> datetime:
    return datetime.fromisoformat(s.replace("Z", "+00:00"))


class ScheduleStore(Protocol):
    """Where schedules are kept: ``FileScheduleStore`` (the API, the tick, ``serve --local``)."""

    def list_all(self) -> list[dict]: ...
    def get(self, sid: str) -> dict | None: ...
    def create(self, rec: dict) -> None: ...
    def replace(self, rec: dict) -> bool: ...
    def delete(self, sid: str) -> bool: ...
    def claim(self, sid: str, fire: str) -> bool: ...
    def ping(self) -> bool: ...


class FileScheduleStore:
    """Schedules as JSON files in the job store (the API, the tick and ``serve --local``)."""

    def __init__(self, root: Path):
        self.dir = Path(root) / "schedules"
        self.dir.mkdir(parents=True, exist_ok=True)

    def list_all(self) -> list[dict]:
        return [r for p in sorted(self.dir.glob("*.json")) if (r := read_json(p))]

    def get(self, sid: str) -> dict | None:
        return read_json(self.dir / f"{sid}.json")

    def create(self, rec: dict) -> None:
        write_json_atomic(self.dir / f"{rec['id']}.json", rec)

    def replace(self, rec: dict) -> bool:
        if not (self.dir / f"{rec['id']}.json").exists():
            return False
        write_json_atomic(self.dir / f"{rec['id']}.json", rec)
        return True

    def delete(self, sid: str) -> bool:
        try:
            os.unlink(self.dir / f"{sid}.json")
            return True
        except FileNotFoundError:
            return False

    def claim(self, sid: str, fire: str) -> bool:
        marker = self.dir / f".fired-{sid}-{fire.replace(':', '')}"
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return False
        self._prune()
        return True

    def _prune(self, older_than_s: float = 7 * 24 * 3600.0) -> None:
        """Remove fire markers older than a week (a fire is never claimed that late)."""
        import time

        limit = time.time() - older_than_s
        for m in self.dir.glob(".fired-*"):
            try:
                if m.stat().st_mtime < limit:
                    m.unlink()
            except FileNotFoundError:
                pass

    def ping(self) -> bool:
        return True


def tick(store: JobStore, schedules: ScheduleStore, dispatcher: Dispatcher, settings: Settings,
         now: datetime | None = None) -> list[str]:
    """Fire every due schedule once; returns the ids of the ensembles launched."""
    from worker.ensembles import EnsembleSpec, create_ensemble

    now = now or datetime.now(UTC)
    launched = []
    for s in schedules.list_all():
        if not s.get("enabled", True) or from_iso(s["next_run"]) > now:
            continue
        fire = s["next_run"]
        if not schedules.claim(s["id"], fire):
            continue
        s["last_run"] = fire
        s["next_run"] = to_iso(next_fire(s["cron"], now))
        try:
            spec = EnsembleSpec.model_validate(s["ensemble"])
            ens, launch = create_ensemble(
                store, s["office"], spec, max_members=settings.max_members,
                max_end_time_s=settings.max_end_time_s, max_frames=settings.max_frames, fire_key=f"{s['id']}@{fire}",
                extra={"schedule": s["id"]})
            if launch:
                launch_ensemble(store, dispatcher, ens)
            s["last_ensemble"] = ens["id"]
            s["fired"] = int(s.get("fired", 0)) + 1
            s["last_error"] = None
            launched.append(ens["id"])
            log.info("schedule %s fired at %s: ensemble %s", s["id"], fire, ens["id"])
        except Exception as e:  # a bad schedule must not stop the others
            s["last_error"] = f"{type(e).__name__}: {e}"
            log.warning("schedule %s: %s", s["id"], s["last_error"])
        s["updated"] = now_iso()
        schedules.replace(s)
    return launched


def launch_ensemble(store: JobStore, dispatcher: Dispatcher, ens: dict) -> dict:
    """Queue an ensemble's members and aggregate; record the task ids."""
    members = {}
    for mid in ens["members"]:
        rec = store.read_job(mid)
        if rec is None:
            raise KeyError(f"member {mid} of ensemble {ens['id']} is not in the store")
        members[mid] = rec["task_id"]
    agg = dispatcher.submit_ensemble(ens["id"], members)

    def upd(r: dict) -> None:
        r["aggregate_task"] = agg

    return store.update_ensemble(ens["id"], upd)
