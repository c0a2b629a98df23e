"""Job states in one place: the states, the typed records and the one table of transitions.

A job (``jobs/<id>/job.json``) and an ensemble (``ensembles/<id>/ensemble.json``, see
``worker/store.py``) carry a ``status`` from the OGC API - Processes vocabulary. Every change
of it in ``worker/`` and ``service/`` is one of the :class:`Reason` rows of :data:`TRANSITIONS`
and goes through :meth:`Record.transition`, run by ``JobStore.change_job`` /
``JobStore.change_ensemble`` inside the record's lock (read, change, write atomically); the store
refuses any other change of ``status`` (``worker/store.py``, ``JobStore._update``).

Where each reason is used:

========  ==============================  =====================================================
reason    from -> to                      by
========  ==============================  =====================================================
claim     accepted, running -> running    ``worker/execute.py`` ``execute_job`` (running: an
                                          attempt whose heartbeat stopped)
finish    running, accepted -> successful ``worker/execute.py`` (accepted: re-queued by the
                                          sweep while this attempt completed);
                                          ``worker/aggregate.py`` (an ensemble)
fail      accepted, running -> failed     ``worker/execute.py`` ``mark_failed``;
                                          ``worker/aggregate.py`` (no member succeeded)
release   running -> accepted             ``worker/execute.py``: an I/O error, the task retries
requeue   accepted, running -> accepted   ``worker/sweep.py`` ``requeue`` (the sweep, and
                                          ``rerun=true`` on a stuck job in ``service/submit.py``);
                                          ``worker/ensembles.py`` (an unfinished member of a
                                          finished ensemble run again)
dismiss   accepted, running -> dismissed  ``worker/execute.py`` ``dismiss_job``;
                                          ``service/routes_ensembles.py`` (an ensemble)
rerun     successful, failed, dismissed   ``service/submit.py`` (``rerun=true``),
          -> accepted                     ``worker/ensembles.py`` (a finished ensemble and its
                                          finished members again)
========  ==============================  =====================================================

A new record is ``accepted`` (``worker/store.py`` ``new_job_record``, ``worker/ensembles.py``).
The stored JSON is unchanged by the typed records: :meth:`Record.from_dict` keeps every key
(unknown ones as extras) and :meth:`Record.to_dict` gives back exactly the keys that were read
or set, with their values, so ``to_dict(from_dict(d)) == d``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, Self

from pydantic import BaseModel, ConfigDict


def now_iso() -> str:
    """A record's time stamp: UTC, milliseconds, ``Z``."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class State(StrEnum):
    """A job's or an ensemble's ``status``; the values are the stored strings."""

    ACCEPTED = "accepted"
    RUNNING = "running"
    SUCCESSFUL = "successful"
    FAILED = "failed"
    DISMISSED = "dismissed"


ACCEPTED, RUNNING, SUCCESSFUL, FAILED, DISMISSED = (State.ACCEPTED, State.RUNNING, State.SUCCESSFUL,
                                                    State.FAILED, State.DISMISSED)
TERMINAL: frozenset[State] = frozenset({SUCCESSFUL, FAILED, DISMISSED})
UNFINISHED: frozenset[State] = frozenset({ACCEPTED, RUNNING})


class Reason(StrEnum):
    """Why a status changes: one row of :data:`TRANSITIONS` each."""

    CLAIM = "claim"
    FINISH = "finish"
    FAIL = "fail"
    RELEASE = "release"
    REQUEUE = "requeue"
    DISMISS = "dismiss"
    RERUN = "rerun"


# reason -> (the states it may leave, the state it goes to); the module docstring says who uses each
TRANSITIONS: dict[Reason, tuple[frozenset[State], State]] = {
    Reason.CLAIM: (frozenset({ACCEPTED, RUNNING}), RUNNING),
    Reason.FINISH: (frozenset({RUNNING, ACCEPTED}), SUCCESSFUL),
    Reason.FAIL: (frozenset({ACCEPTED, RUNNING}), FAILED),
    Reason.RELEASE: (frozenset({RUNNING}), ACCEPTED),
    Reason.REQUEUE: (frozenset({ACCEPTED, RUNNING}), ACCEPTED),
    Reason.DISMISS: (frozenset({ACCEPTED, RUNNING}), DISMISSED),
    Reason.RERUN: (TERMINAL, ACCEPTED),
}


class IllegalTransition(ValueError):
    """A status change that :data:`TRANSITIONS` does not allow."""

    def __init__(self, current: str, reason: str | None, target: str | None = None):
        self.current, self.reason, self.target = current, reason, target
        if reason is None:
            msg = f"no transition from {current!r} to {target!r} in worker.jobs.TRANSITIONS"
        else:
            frm, to = TRANSITIONS[Reason(reason)]
            msg = (f"cannot {reason} a record that is {current!r} (it goes from "
                   f"{', '.join(sorted(frm))} to {to.value})")
        super().__init__(msg)


def allowed(current: str, reason: Reason) -> bool:
    """True when a record in state ``current`` may change for ``reason``."""
    return current in TRANSITIONS[reason][0]


def target_of(current: str, reason: Reason) -> State:
    """The state ``reason`` takes a ``current`` record to; :class:`IllegalTransition` if none."""
    if not allowed(current, reason):
        raise IllegalTransition(str(current), reason.value)
    return TRANSITIONS[reason][1]


def allowed_pairs() -> set[tuple[State, State]]:
    """Every (from, to) pair some reason allows."""
    return {(f, to) for frm, to in TRANSITIONS.values() for f in frm}


def check_change(before: str, after: str) -> None:
    """Refuse a change of status from ``before`` to ``after`` that no reason allows."""
    if before != after and (before, after) not in allowed_pairs():
        raise IllegalTransition(str(before), None, str(after))


class Record(BaseModel):
    """A stored record with a status; unknown keys are kept (``extra="allow"``)."""

    model_config = ConfigDict(extra="allow")

    id: str
    status: State
    message: str | None = None
    created: str | None = None
    updated: str | None = None
    finished: str | None = None
    error: dict[str, Any] | str | None = None  # {field, message, type}; a string read as it is

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        return cls.model_validate(dict(data))

    def to_dict(self) -> dict[str, Any]:
        """The JSON object as stored: exactly the keys read or set, the status as its string."""
        out = self.model_dump(exclude_unset=True)
        out["status"] = self.status.value
        return out

    def transition(self, reason: Reason, **fields: Any) -> State:
        """Change the status for ``reason`` (refused with :class:`IllegalTransition` when the
        table does not allow it from the current state) and set ``fields``; returns the new state."""
        self.status = target_of(self.status, reason)
        self.set(**fields)
        return self.status

    def set(self, **fields: Any) -> None:
        """Set fields (known or extra), never ``status`` (that is :meth:`transition`'s)."""
        if "status" in fields:
            raise IllegalTransition(str(self.status), None, str(fields["status"]))
        for k, v in fields.items():
            setattr(self, k, v)

    def drop(self, keys: Iterable[str]) -> None:
        """Remove keys from the stored record (known fields back to unset, extras deleted)."""
        extra = self.__pydantic_extra__ if self.__pydantic_extra__ is not None else {}
        for k in keys:
            if k in type(self).model_fields:
                setattr(self, k, type(self).model_fields[k].default)
                self.__pydantic_fields_set__.discard(k)
            else:
                extra.pop(k, None)

    def get(self, key: str, default: Any = None) -> Any:
        """A field or an extra key by name (as on the stored dict)."""
        if key in type(self).model_fields:
            return getattr(self, key) if key in self.model_fields_set else default
        return (self.__pydantic_extra__ or {}).get(key, default)


class JobRecord(Record):
    """``jobs/<id>/job.json`` (made by ``worker/store.py`` ``new_job_record``)."""

    office: str | None = None
    run_id: str | None = None
    kind: str | None = None
    progress: float | int | None = None
    sim_time_s: float | int | None = None
    started: str | None = None
    attempts: int = 0
    task_id: str | None = None
    attempt_token: str | None = None
    worker: str | None = None
    heartbeat: float | int | None = None
    queued: str | None = None
    requeues: int = 0
    ensemble: str | None = None
    inputs: dict[str, Any] | None = None
    model: dict[str, Any] | None = None
    summary: dict[str, Any] | None = None
    timings: dict[str, Any] | None = None


class EnsembleRecord(Record):
    """``ensembles/<id>/ensemble.json`` (made by ``worker/ensembles.py`` ``create_ensemble``); its
    stored status is accepted until the aggregate, the members' states give the rest."""

    office: str | None = None
    members: list[str] = []
    products: list[str] = []


# ----------------------------------------------------------------------------- job changes
# Each runs inside ``JobStore.change_job`` (the record's lock) and returns what happened.

class Claim(StrEnum):
    """What ``claim`` did."""

    CLAIMED = "claimed"  # this attempt runs the job
    LEFT = "left"  # finished, or another attempt with a live heartbeat runs it
    OVER = "over"  # the attempt limit is spent (the caller fails the job)


def claim(rec: JobRecord, *, token: str, worker: str, max_attempts: int, heartbeat: float,
          alive: Callable[[JobRecord], bool]) -> Claim:
    """Take the job for the attempt ``token`` (``worker/execute.py``); every claim counts an
    attempt, so a job whose workers keep dying stops at ``max_attempts``. ``alive(rec)``: the
    running attempt still shows a heartbeat."""
    if not allowed(rec.status, Reason.CLAIM):
        return Claim.LEFT
    if rec.status == RUNNING and rec.attempt_token and alive(rec):
        return Claim.LEFT
    rec.attempts = int(rec.attempts) + 1
    if rec.attempts > max_attempts:
        return Claim.OVER
    rec.transition(Reason.CLAIM, attempt_token=token, heartbeat=heartbeat, worker=worker, started=now_iso(),
                   progress=0.0, sim_time_s=0.0, message=f"running on {worker} (attempt {rec.attempts})")
    return Claim.CLAIMED


def fail(rec: Record, message: str, field: str | None = None, type_: str = "internal_error") -> bool:
    """Fail an unfinished job or ensemble; False when it had finished already."""
    if not allowed(rec.status, Reason.FAIL):
        return False
    rec.transition(Reason.FAIL, finished=now_iso(), message=message,
                   error={"field": field, "message": message, "type": type_})
    return True


def release(rec: JobRecord, token: str, message: str) -> bool:
    """Give the attempt ``token``'s job back to the queue after an I/O error (the task retries);
    the attempt is not counted (not a lost worker). False when the attempt no longer owns it."""
    if not (allowed(rec.status, Reason.RELEASE) and rec.attempt_token == token):
        return False
    rec.transition(Reason.RELEASE, attempts=max(0, int(rec.attempts) - 1), message=message)
    return True


def requeue(rec: JobRecord, task_id: str, reason: str) -> bool:
    """Queue an unfinished job again under a new task id (``worker/sweep.py``); a running
    attempt loses its token and stops at its next progress call."""
    if not allowed(rec.status, Reason.REQUEUE):
        return False
    if rec.status == RUNNING:
        rec.set(attempt_token=None)
    rec.transition(Reason.REQUEUE, task_id=task_id, queued=now_iso(), message=f"re-queued: {reason}",
                   requeues=int(rec.requeues) + 1)
    return True


def dismiss(rec: Record, message: str = "dismissed by request") -> bool:
    """Dismiss an unfinished job or ensemble; False when it had finished already."""
    if not allowed(rec.status, Reason.DISMISS):
        return False
    rec.transition(Reason.DISMISS, finished=now_iso(), message=message)
    return True


RERUN_DROPS = ("started", "finished", "model", "error", "timings", "summary", "attempt_token", "worker",
               "heartbeat")


def rerun(rec: JobRecord, task_id: str) -> None:
    """Reset a finished job for a rerun under task ``task_id`` (its outputs are removed by the
    caller); :class:`IllegalTransition` when it has not finished."""
    target_of(rec.status, Reason.RERUN)
    rec.drop(RERUN_DROPS)
    rec.transition(Reason.RERUN, message="queued (rerun)", progress=0.0, sim_time_s=0.0, attempts=0,
                   task_id=task_id, created=now_iso(), started=None, finished=None, error=None)
