"""The one I/O retry policy (worker/retry.py): the Celery tasks' countdown and serve --local's loop."""

from __future__ import annotations

import pytest

from worker.retry import MAX_BACKOFF_S, backoff_s, retry_io


def test_backoff_doubles_up_to_the_cap():
    assert [backoff_s(n) for n in range(8)] == [1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 60.0, 60.0]
    assert backoff_s(100) == MAX_BACKOFF_S == 60.0


def test_retry_io_waits_by_the_policy_then_gives_up():
    calls, slept = [], []

    def broken():
        calls.append(1)
        raise OSError(5, "disk went away")

    out = retry_io(broken, 3, lambda e: f"gave up: {e.strerror}", sleep=slept.append)
    assert out == "gave up: disk went away" and len(calls) == 4 and slept == [1.0, 2.0, 4.0]


def test_retry_io_returns_once_it_works_and_lets_other_errors_through():
    left, slept = [2], []

    def flaky():
        if left[0]:
            left[0] -= 1
            raise OSError("busy")
        return "ok"

    assert retry_io(flaky, 5, lambda e: "no", sleep=slept.append) == "ok" and slept == [1.0, 2.0]
    with pytest.raises(LookupError):
        retry_io(lambda: (_ for _ in ()).throw(LookupError("missing")), 3, lambda e: "no", sleep=slept.append)
    assert retry_io(lambda: "now", 0, lambda e: "no") == "now"


def test_local_threads_retry_by_it_then_fail_the_job(tmp_path, monkeypatch):
    from worker import execute, retry
    from worker.local import LocalDispatcher
    from worker.settings import Settings
    from worker.store import JobStore, new_job_record, write_json_atomic

    store = JobStore(tmp_path).ensure()
    jid = "ab" * 16
    store.job_dir(jid).mkdir(parents=True)
    write_json_atomic(store.job_dir(jid) / "job.json", new_job_record(jid, "north", "r" * 64, {}, "t1"))
    tries = []

    def broken(*a, **k):
        tries.append(1)
        raise OSError(5, "disk went away")

    slept: list[float] = []
    monkeypatch.setattr(execute, "execute_job", broken)
    monkeypatch.setattr(retry.retry_io, "__defaults__", (slept.append,))
    d = LocalDispatcher(Settings(job_store=tmp_path, local=True, io_retries=2, local_workers=1), store)
    try:
        assert d._run(jid) == {"job": jid, "status": "failed"}
    finally:
        d.close()
    assert len(tries) == 3 and slept == [1.0, 2.0]
    rec = store.read_job(jid)
    assert rec["error"]["type"] == "io_error" and "disk went away" in rec["message"]


def test_the_tasks_count_down_by_it():
    from pathlib import Path

    tasks = (Path(__file__).resolve().parents[2] / "worker" / "tasks.py").read_text()
    assert tasks.count("countdown=backoff_s(") == 3 and "2 **" not in tasks
