"""The re-queue sweep: the job store is the record of every job, Redis only carries its task.

A Redis restart without persistence loses the queue and the unacknowledged tasks; a worker
killed in a job leaves its task unacknowledged until the visibility timeout. ``sweep`` (run by
every worker at start and every ``RUNOUT_SWEEP_S``, see ``worker.tasks``) finds such jobs in the
store and queues them again:

* ``accepted`` jobs whose task id is neither in the broker's queue nor among its unacknowledged
  (taken) tasks, ``RUNOUT_REQUEUE_GRACE_S`` after they were queued;
* ``running`` jobs whose heartbeat (``worker.store.JobStore.heartbeat``) is older than
  ``RUNOUT_STALE_AFTER_S``: back to ``accepted`` and queued again; the attempt limit
  (``RUNOUT_MAX_ATTEMPTS``) still holds, since every claim counts an attempt;
* ensembles whose members are all finished but which have no aggregate (the chord's state was
  in Redis): the aggregate task is sent again (it is idempotent).

Each re-queue changes the job's task id under the record's lock first, so two workers sweeping
at once queue a job once. A job delivered twice anyway runs once: ``worker.execute.execute_job``
does not take a job another attempt is running with a live heartbeat.
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from datetime import datetime
from typing import Any

from worker.store import ACCEPTED, RUNNING, TERMINAL, JobStore, now_iso

log = logging.getLogger("runout.sweep")


def _age(iso: str | None) -> float:
    if not iso:
        return float("inf")
    try:
        return time.time() - datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()
    except ValueError:
        return float("inf")


def broker_task_ids(redis_client: Any, queue: str) -> set[str]:
    """Task ids in the Redis queue list and in kombu's hash of unacknowledged messages."""
    ids: set[str] = set()
    for raw in redis_client.lrange(queue, 0, -1):
        try:
            ids.add(json.loads(raw)["headers"]["id"])
        except (ValueError, KeyError, TypeError):
            pass
    for raw in redis_client.hvals("unacked"):
        try:
            ids.add(json.loads(raw)[0]["headers"]["id"])
        except (ValueError, KeyError, TypeError, IndexError):
            pass
    return ids


def requeue(store: JobStore, dispatcher: Any, job_id: str, reason: str,
            condition: Any = None) -> dict | None:
    """Give job ``job_id`` a new task id and queue it, if ``condition(record)`` still holds
    under the record's lock (default: not finished). Returns the record, or None if left."""
    task_id = uuid.uuid4().hex
    done = {"ok": False}

    def upd(r: dict) -> None:
        if r["status"] in TERMINAL or (condition is not None and not condition(r)):
            return
        done["ok"] = True
        if r["status"] == RUNNING:
            r["attempt_token"] = None  # the lost attempt, if it still runs, stops at its next progress
        r.update(status=ACCEPTED, task_id=task_id, queued=now_iso(), message=f"re-queued: {reason}")
        r["requeues"] = int(r.get("requeues", 0)) + 1

    rec = store.update_job(job_id, upd)
    if not done["ok"]:
        return None
    dispatcher.submit_job(job_id, task_id)
    log.warning("job %s re-queued (%s)", job_id, reason)
    return rec


def sweep(store: JobStore, dispatcher: Any, live_ids: set[str], settings: Any) -> dict[str, list[str]]:
    """One pass over the store (see the module); ``live_ids``: the broker's task ids."""
    out: dict[str, list[str]] = {"accepted": [], "running": [], "aggregate": []}
    grace, stale = settings.requeue_grace_s, settings.stale_after
    for rec in list(store.all_records("jobs")):
        jid, st = rec.get("id"), rec.get("status")
        if not isinstance(jid, str):
            continue
        try:
            if st == ACCEPTED and rec.get("task_id") not in live_ids and \
                    _age(rec.get("queued") or rec.get("created")) > grace:
                tid = rec.get("task_id")
                if requeue(store, dispatcher, jid, "its task was not in the broker",
                           lambda r, tid=tid: r["status"] == ACCEPTED and r.get("task_id") == tid):
                    out["accepted"].append(jid)
            elif st == RUNNING and store.heartbeat_age(jid, rec) > stale:
                tok = rec.get("attempt_token")
                if requeue(store, dispatcher, jid, f"the worker {rec.get('worker')} stopped its heartbeat",
                           lambda r, tok=tok, jid=jid: r["status"] == RUNNING and r.get("attempt_token") == tok
                           and store.heartbeat_age(jid, r) > stale):
                    out["running"].append(jid)
        except (KeyError, OSError) as e:  # removed meanwhile, or an unreadable folder
            log.debug("sweep: job %s skipped: %s", jid, e)
    for ens in list(store.all_records("ensembles")):
        if ens.get("status") in TERMINAL or _age(ens.get("updated")) <= grace or \
                ens.get("aggregate_task") in live_ids:  # its aggregate waits in the queue
            continue
        members = [store.read_job(m) or {} for m in ens.get("members", [])]
        if members and all(m.get("status") in TERMINAL for m in members) and \
                min(_age(m.get("updated")) for m in members) > grace:
            agg = dispatcher.submit_aggregate(ens["id"])
            store.update_ensemble(ens["id"], lambda r, agg=agg: r.update(aggregate_task=agg))  # and its time
            out["aggregate"].append(ens["id"])
            log.warning("ensemble %s: members finished without an aggregate; aggregate sent again", ens["id"])
    return out
