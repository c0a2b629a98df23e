"""Fuzzing the REST API against its own OpenAPI schema (schemathesis): no request gets a 5xx.

The app is the real one (``service.app.create_app``) on the session's Redis DB, with a queue
no worker consumes (nothing the fuzzer queues runs) and its own job store holding one job, so
that paths with a job id reach the handlers. ``MAX_EXAMPLES`` per operation bounds the run
(about 1100 cases over the schema's 17 operations with the explicit and boundary ones;
``/readyz`` is left out: it takes no input and answers 503 here by design).
"""

from __future__ import annotations

import copy
import json

import pytest
import schemathesis
import svc_rasters as R
from hypothesis import HealthCheck, settings

pytestmark = pytest.mark.service

MAX_EXAMPLES = 30  # per operation (17): about 1100 cases with the explicit and boundary ones
KEY = "fuzz-key-0123"
SEEN = {"cases": 0, "5xx": [], "by_status": {}}


@pytest.fixture(scope="module")
def fuzz_app(tmp_path_factory, redis_server):
    from fastapi.testclient import TestClient

    from service.app import create_app
    from worker.settings import Settings

    store = tmp_path_factory.mktemp("fuzz-store")
    s = Settings(job_store=store, api_keys=f"north={KEY}", redis_url=redis_server, queue="runout-fuzz",
                 rate_limit=0, max_upload_mb=5, max_particles=5000, max_cells=100_000, max_end_time_s=600)
    app = create_app(s)
    d = tmp_path_factory.mktemp("fuzz-inputs")
    dtm, rel = R.write_dtm(d / "dtm.tif"), R.write_release(d / "r.tif")
    with TestClient(app, headers={"X-API-Key": KEY}) as c:
        scn = copy.deepcopy(R.SCENARIO)
        r = c.post("/v1/jobs", files={"dtm": ("dtm.tif", dtm.read_bytes()), "release": ("r.tif", rel.read_bytes())},
                   data={"scenario": json.dumps(scn)})
        assert r.status_code == 202, r.text
    return app


@pytest.fixture(scope="module")
def api_schema(fuzz_app):
    return schemathesis.openapi.from_asgi("/openapi.json", fuzz_app)


# /readyz answers 503 by design here (no worker consumes this queue); it takes no input
schema = schemathesis.pytest.from_fixture("api_schema").exclude(path="/readyz")


@schema.parametrize()
@settings(max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_no_server_error(case):
    resp = case.call(headers={"X-API-Key": KEY})
    SEEN["cases"] += 1
    SEEN["by_status"][resp.status_code] = SEEN["by_status"].get(resp.status_code, 0) + 1
    if resp.status_code >= 500:
        SEEN["5xx"].append(f"{case.method} {case.formatted_path}: {resp.status_code} {resp.text[:200]}")
    assert resp.status_code < 500, resp.text


def test_fuzz_ran(capsys):
    """The fuzz run above made cases and none got a 5xx (its count, printed)."""
    with capsys.disabled():
        print(f"\n[measure] API fuzz: {SEEN['cases']} cases, {len(SEEN['5xx'])} with 5xx, "
              f"statuses {dict(sorted(SEEN['by_status'].items()))}")
    assert SEEN["cases"] >= 100 and not SEEN["5xx"], SEEN["5xx"][:5]
