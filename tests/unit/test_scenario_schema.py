"""The typed scenario schema (engine.config, engine.law_params): the law fields are
discriminated unions on ``law``, validated once; ``runout schema`` prints the JSON Schema and
the API serves it at GET /v1/scenario-schema (referenced from the ``scenario`` form field)."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from engine.config import load_scenario, scenario_schema
from engine.errors import ScenarioError
from engine.law_params import DRAG, EROSION, RHEOLOGY, VoellmyParams

ROOT = Path(__file__).resolve().parents[2]
FIELDS = {"rheology": RHEOLOGY, "fluid_rheology": RHEOLOGY, "interaction": DRAG, "erosion": EROSION}


def _cli_schema() -> dict:
    out = subprocess.run([sys.executable, "-m", "engine.cli", "schema"], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def schema():
    return _cli_schema()


def _union(schema, field):
    prop = schema["$defs"]["ModelSection"]["properties"][field]
    return prop if "discriminator" in prop else next(a for a in prop["anyOf"] if "discriminator" in a)


def test_every_law_is_in_its_field_union(schema):
    for field, table in FIELDS.items():
        u = _union(schema, field)
        assert u["discriminator"]["propertyName"] == "law"
        assert set(u["discriminator"]["mapping"]) == set(table), field


def test_voellmy_shows_its_parameters_ranges_and_units(schema):
    v = schema["$defs"]["VoellmyParams"]["properties"]
    assert {"law", "mu", "phi_deg", "xi"} <= set(v)
    assert v["xi"]["exclusiveMinimum"] == 0.0 and v["xi"]["maximum"] == 1e6 and "m/s2" in v["xi"]["description"]
    mu = next(a for a in v["mu"]["anyOf"] if a.get("type") == "number")
    assert mu["minimum"] == 0.0 and "eq. 2.101" in v["mu"]["description"]
    assert schema["$defs"]["VoellmyParams"]["additionalProperties"] is False


def test_shipped_scenarios_validate_against_the_json_schema(schema):
    """The JSON Schema is the one pydantic checks: every shipped scenario passes it, and a law
    table with a parameter out of range or of another law fails it."""
    validator = jsonschema.Draft202012Validator(schema)
    paths = sorted((ROOT / "scenarios").glob("*.toml"))
    assert len(paths) >= 5
    for p in paths:
        validator.validate(tomllib.loads(p.read_text()))
    bad = tomllib.loads((ROOT / "scenarios" / "incline_voellmy.toml").read_text())
    bad["model"]["rheology"] = {"law": "voellmy", "mu": 0.2, "xi": -5.0}
    assert not validator.is_valid(bad)
    bad["model"]["rheology"] = {"law": "voellmy", "mu": 0.2, "n": 0.03}  # manning's n on voellmy
    assert not validator.is_valid(bad)
    with pytest.raises(ScenarioError) as e:
        load_scenario(bad)
    assert e.value.field == "model.rheology.n"  # the union's tag is not in the key


def test_laws_are_validated_once_into_their_models():
    scn = load_scenario(ROOT / "scenarios" / "incline_voellmy.toml")
    assert isinstance(scn.model.rheology, VoellmyParams)
    assert scn.model.erosion.law == "none"  # the default, a model too
    with pytest.raises(ScenarioError) as e:
        load_scenario({**tomllib.loads((ROOT / "scenarios" / "incline_voellmy.toml").read_text()),
                       "model": {"rheology": {"law": "coulomb"}}})
    assert e.value.field == "model.rheology" and "known laws: frictional, voellmy" in str(e.value)


def test_the_api_serves_the_schema(tmp_path):
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.submit import Settings

    with TestClient(create_app(Settings(job_store=tmp_path, api_keys="north=k", local=True))) as c:
        r = c.get("/v1/scenario-schema")  # public: no key needed
        assert r.status_code == 200
        assert r.json() == scenario_schema()
        form = c.get("/openapi.json").json()
        text = json.dumps(form["components"]["schemas"])
        assert "/v1/scenario-schema" in text
