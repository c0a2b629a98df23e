"""Job states (worker/jobs.py): the one transition table, the typed records that round-trip the
stored JSON, and the store and worker code paths going through the table (no Redis)."""

from __future__ import annotations

import itertools
import json

import pytest

from worker import jobs
from worker.jobs import (
    ACCEPTED,
    DISMISSED,
    FAILED,
    RUNNING,
    SUCCESSFUL,
    TRANSITIONS,
    EnsembleRecord,
    IllegalTransition,
    JobRecord,
    Reason,
    State,
)
from worker.store import JobStore, new_job_record, write_json_atomic

ALL = list(State)
# the table as the module docstring gives it: reason -> (from, to)
EXPECTED = {
    "claim": ({"accepted", "running"}, "running"),
    "finish": ({"running", "accepted"}, "successful"),
    "fail": ({"accepted", "running"}, "failed"),
    "release": ({"running"}, "accepted"),
    "requeue": ({"accepted", "running"}, "accepted"),
    "dismiss": ({"accepted", "running"}, "dismissed"),
    "rerun": ({"successful", "failed", "dismissed"}, "accepted"),
}


def _job(status: str = "accepted", **extra) -> JobRecord:
    rec = new_job_record("ab" * 16, "north", "r" * 64, {"dtm": {"sha256": "x"}}, "t1", kind="job")
    rec.update(status=status, **extra)
    return JobRecord.from_dict(rec)


def test_the_table_is_the_documented_one():
    assert {r.value: ({s.value for s in frm}, to.value) for r, (frm, to) in TRANSITIONS.items()} == EXPECTED
    assert [s.value for s in State] == ["accepted", "running", "successful", "failed", "dismissed"]
    assert jobs.TERMINAL == {SUCCESSFUL, FAILED, DISMISSED}
    # a finished record leaves its state only by a rerun
    for reason, (frm, _) in TRANSITIONS.items():
        assert (frm & jobs.TERMINAL == set()) == (reason is not Reason.RERUN), reason


@pytest.mark.parametrize("reason", list(Reason))
def test_every_allowed_transition_works(reason):
    frm, to = TRANSITIONS[reason]
    for state in frm:
        for kind in (JobRecord, EnsembleRecord):
            rec = kind.from_dict({"id": "c" * 32, "status": state.value, "message": "before"})
            assert rec.transition(reason, message="after") is to
            assert rec.status is to and rec.message == "after"
            assert rec.to_dict()["status"] == to.value and isinstance(rec.to_dict()["status"], str)


@pytest.mark.parametrize("reason", list(Reason))
def test_every_other_state_is_refused(reason):
    frm, _ = TRANSITIONS[reason]
    refused = [s for s in ALL if s not in frm]
    assert refused, reason  # every reason refuses some state
    for state in refused:
        rec = _job(state.value, message="kept")
        with pytest.raises(IllegalTransition, match=f"cannot {reason.value} a record that is '{state.value}'"):
            rec.transition(reason, message="changed")
        assert rec.status is state and rec.message == "kept"
        assert not jobs.allowed(state, reason)


def test_every_pair_outside_the_table_is_refused():
    pairs = jobs.allowed_pairs()
    assert (ACCEPTED, RUNNING) in pairs and (SUCCESSFUL, ACCEPTED) in pairs
    refused = set()
    for a, b in itertools.product(ALL, ALL):
        if a == b or (a, b) in pairs:
            jobs.check_change(a, b)
        else:
            refused.add((a, b))
            with pytest.raises(IllegalTransition, match="no transition"):
                jobs.check_change(a, b)
    # a finished record goes nowhere but back to accepted (successful -> running, failed -> dismissed ...)
    assert refused == {(t, x) for t in jobs.TERMINAL for x in ALL if x not in (t, ACCEPTED)}
    assert len(refused) == 9


def test_status_is_set_only_by_a_transition():
    rec = _job()
    with pytest.raises(IllegalTransition):
        rec.set(status="running", message="x")
    assert rec.status is ACCEPTED and rec.message == "queued"


RECORDS = [
    new_job_record("ab" * 16, "north", "r" * 64, {"dtm": {"sha256": "x", "file": "inputs/dtm.tif"}}, "t1",
                   kind="job", n_particles=1200, n_cells=4000, crs="EPSG:32633", dimension="2d", model={"phases": 1}),
    {  # a finished member, as execute_job leaves it; ints stay ints, floats floats, unknown keys kept
        "id": "cd" * 16, "office": "south", "status": "successful", "progress": 1.0, "sim_time_s": 12,
        "attempts": 2, "requeues": 1, "attempt_token": "a1b2", "heartbeat": 1765000000.25, "worker": "w@h",
        "created": "2026-01-01T00:00:00.000Z", "updated": "2026-01-01T00:01:00.000Z", "started": None,
        "finished": "2026-01-01T00:01:00.000Z", "summary": {"runout_m": 123.5, "n_steps": 400, "nan": None},
        "timings": {"queued_s": 0.5, "run_s": 3, "engine_wall_s": None}, "error": None, "ensemble": "e" * 32,
        "member_index": 3, "params": {"model.rheology.mu": 0.2}, "kind": "member", "future_field": [1, {"a": 2}],
    },
    {"id": "ef" * 16, "status": "failed", "error": {"field": None, "message": "m", "type": "io_error"}},
]


@pytest.mark.parametrize("raw", RECORDS)
def test_a_record_round_trips_to_identical_json(raw):
    rec = JobRecord.from_dict(raw)
    back = rec.to_dict()
    assert json.dumps(back, sort_keys=True) == json.dumps(raw, sort_keys=True)
    assert set(back) == set(raw)  # no key added (defaults are not written), none lost
    assert rec.get("member_index", "absent") == raw.get("member_index", "absent")
    assert rec.get("summary", "absent") == raw.get("summary", "absent")


def test_ensemble_record_round_trips():
    raw = {"id": "e" * 32, "office": "north", "status": "accepted", "members": ["a" * 32], "params": [{}],
           "spec": {"base_job": "b" * 32}, "products": [], "finished": None, "fire_key": None, "seed": 7}
    assert json.dumps(EnsembleRecord.from_dict(raw).to_dict(), sort_keys=True) == json.dumps(raw, sort_keys=True)


def test_rerun_drops_the_last_run_and_counts_afresh():
    rec = JobRecord.from_dict(RECORDS[1])
    jobs.rerun(rec, task_id="t2")
    d = rec.to_dict()
    assert d["status"] == "accepted" and d["task_id"] == "t2" and d["attempts"] == 0 and d["progress"] == 0.0
    for k in ("summary", "timings", "model", "attempt_token", "worker", "heartbeat"):
        assert k not in d, k
    assert d["started"] is None and d["finished"] is None and d["error"] is None
    assert d["future_field"] == [1, {"a": 2}] and d["params"] == {"model.rheology.mu": 0.2}
    with pytest.raises(IllegalTransition):
        jobs.rerun(_job("running"), task_id="t3")


def test_claim_counts_attempts_and_leaves_a_live_attempt():
    rec = _job()
    kw = dict(token="tok", worker="w", max_attempts=2, heartbeat=1.0)
    assert jobs.claim(rec, alive=lambda r: False, **kw) is jobs.Claim.CLAIMED
    assert rec.status is RUNNING and rec.attempts == 1 and rec.attempt_token == "tok"
    assert jobs.claim(rec, alive=lambda r: True, **kw) is jobs.Claim.LEFT and rec.attempts == 1
    assert jobs.claim(rec, alive=lambda r: False, **kw) is jobs.Claim.CLAIMED and rec.attempts == 2
    assert jobs.claim(rec, alive=lambda r: False, **kw) is jobs.Claim.OVER and rec.status is RUNNING
    assert jobs.claim(_job("dismissed"), alive=lambda r: False, **kw) is jobs.Claim.LEFT


# ----------------------------------------------------------------------------- through the store
def _store_job(tmp_path, status="accepted", **extra) -> tuple[JobStore, str]:
    store = JobStore(tmp_path).ensure()
    jid = "ab" * 16
    d = store.job_dir(jid)
    d.mkdir(parents=True)
    rec = new_job_record(jid, "north", "r" * 64, {}, "t1", kind="job")
    rec.update(status=status, **extra)
    write_json_atomic(d / "job.json", rec)
    write_json_atomic(d / "scenario.json", {"scenario": {}})
    return store, jid


def test_the_store_refuses_a_status_change_outside_the_table(tmp_path):
    store, jid = _store_job(tmp_path, status="dismissed")
    before = (store.job_dir(jid) / "job.json").read_text()
    with pytest.raises(ValueError, match="outside worker.jobs"):
        store.update_job(jid, lambda r: r.update(status="running"))
    with pytest.raises(IllegalTransition):
        store.change_job(jid, lambda r: setattr(r, "status", State.RUNNING))
    assert (store.job_dir(jid) / "job.json").read_text() == before
    store.update_job(jid, lambda r: r.update(note="a non-status change"))  # still allowed
    assert store.read_job(jid)["note"] == "a non-status change"


@pytest.fixture
def spy(monkeypatch):
    """The reasons of every transition made (Record.transition wrapped)."""
    seen: list[tuple[str, str, str]] = []
    real = jobs.Record.transition

    def wrapped(self, reason, **fields):
        before = self.status.value
        after = real(self, reason, **fields)
        seen.append((before, reason.value, after.value))
        return after

    monkeypatch.setattr(jobs.Record, "transition", wrapped)
    return seen


@pytest.fixture
def fake_engine(monkeypatch):
    """engine.api.run writes two products and a summary; load_scenario passes the raw dict."""
    from engine import api, config

    calls = {"fail": None}

    def run(scn, base_dir, out, progress=None):
        if calls["fail"] is not None:
            raise calls["fail"]
        out.mkdir(parents=True)
        progress(0.5, 1.0)
        (out / "max_depth.tif").write_bytes(b"tif")
        (out / "summary.json").write_text("{}")
        progress(1.0, 2.0)
        return {"sim_time_s": 2.0, "wall_s": 0.1, "runout_m": 42.0, "model": {"phases": 1}}

    monkeypatch.setattr(api, "run", run)
    monkeypatch.setattr(config, "load_scenario", lambda raw, base_dir=None: raw)
    return calls


def test_execute_claims_then_finishes_through_the_table(tmp_path, spy, fake_engine):
    from worker.execute import execute_job

    store, jid = _store_job(tmp_path)
    assert execute_job(store, jid, worker="w1") == {"job": jid, "status": "successful"}
    assert spy == [("accepted", "claim", "running"), ("running", "finish", "successful")]
    rec = store.read_job(jid)
    assert rec["attempts"] == 1 and rec["worker"] == "w1" and rec["progress"] == 1.0 and rec["sim_time_s"] == 2.0
    assert rec["summary"] == {"runout_m": 42.0, "sim_time_s": 2.0, "wall_s": 0.1} and rec["model"] == {"phases": 1}
    assert (store.job_dir(jid) / "outputs" / "max_depth.tif").read_bytes() == b"tif"
    assert not list(store.job_dir(jid).glob(".work-*"))
    # delivered again: nothing runs, no transition
    assert execute_job(store, jid)["status"] == "successful" and len(spy) == 2
    # a rerun resets it through the table, and it runs again
    store.change_job(jid, lambda r: jobs.rerun(r, "t2"))
    assert store.read_job(jid)["status"] == "accepted" and "summary" not in store.read_job(jid)
    assert execute_job(store, jid)["status"] == "successful"
    assert [s[1] for s in spy] == ["claim", "finish", "rerun", "claim", "finish"]


def test_io_error_releases_and_a_domain_error_fails(tmp_path, spy, fake_engine):
    from engine.errors import ScenarioError
    from worker.execute import dismiss_job, execute_job

    store, jid = _store_job(tmp_path)
    fake_engine["fail"] = OSError(5, "disk went away")
    with pytest.raises(OSError):
        execute_job(store, jid)
    assert spy == [("accepted", "claim", "running"), ("running", "release", "accepted")]
    assert store.read_job(jid)["attempts"] == 0
    fake_engine["fail"] = ScenarioError("bad", field="model")
    assert execute_job(store, jid)["status"] == "failed"
    assert spy[-2:] == [("accepted", "claim", "running"), ("running", "fail", "failed")]
    assert store.read_job(jid)["error"] == {"field": "model", "message": "bad", "type": "ScenarioError"}
    assert dismiss_job(store, jid)["status"] == "failed" and len(spy) == 4  # finished: nothing to dismiss


def test_dismissed_job_is_not_claimed(tmp_path, spy, fake_engine):
    from worker.execute import dismiss_job, execute_job

    store, jid = _store_job(tmp_path)
    assert dismiss_job(store, jid)["status"] == "dismissed"
    assert execute_job(store, jid)["status"] == "dismissed"
    assert spy == [("accepted", "dismiss", "dismissed")]


def test_sweep_requeues_a_dead_attempt_through_the_table(tmp_path, spy):
    from worker.settings import Settings
    from worker.sweep import sweep

    store, jid = _store_job(tmp_path, status="running", attempt_token="old", heartbeat=1.0)

    class Sent:
        def __init__(self):
            self.jobs = []

        def submit_job(self, job_id, task_id):
            self.jobs.append((job_id, task_id))
            return task_id

    sent = Sent()
    out = sweep(store, sent, set(), Settings(job_store=tmp_path, heartbeat_s=1, stale_after_s=4))
    assert out["running"] == [jid] and spy == [("running", "requeue", "accepted")]
    rec = store.read_job(jid)
    assert rec["attempt_token"] is None and rec["task_id"] == sent.jobs[0][1] and rec["requeues"] == 1


def test_a_record_with_a_string_error_is_read_and_kept():
    raw = {"id": "ab" * 16, "status": "failed", "error": "an older record's message"}
    rec = JobRecord.from_dict(raw)
    assert rec.to_dict() == raw
    rec.transition(Reason.RERUN)
    assert rec.to_dict()["status"] == "accepted"
