"""Every run tells what it lost (issue 10 item 6): mass leaving the DTM, with the edge it left
by and the nodes removed, and a run ended by end_time rather than by coming to rest; each is a
sentence in ``summary.json``'s ``warnings`` and a ``warning:`` line on stderr, and the printed
summary shows the volume that left."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import tomli_w

from engine import api
from engine.config import load_scenario


def _d(dim=1, end=8.0):
    d = {
        "scenario": {"name": "off-the-edge", "end_time": end, "output_interval": 1.0, "dimension": dim},
        "terrain": {"kind": "plane", "slope_deg": 30.0, "length": 60.0, "cell": 0.5},
        "release": {"box": {"x": [30.0, 50.0], "thickness": 1.0}, "solid_fraction": 1.0},
        "model": {"rheology": {"law": "voellmy", "mu": 0.1, "xi": 1000.0}, "pore_pressure": {"model": "none"}},
        "numerics": {"spacing": 0.5},
    }
    if dim == 2:
        d["terrain"]["width"] = 40.0
        d["release"]["box"]["y"] = [-5.0, 5.0]
        d["numerics"]["spacing"] = 1.0
    return d


@pytest.mark.parametrize("dim", [1, 2])
def test_mass_leaving_the_dtm_is_reported_with_its_edge(dim, tmp_path):
    s = api.run(load_scenario(_d(dim)), None, tmp_path / "out")
    left = s["volume_left_domain_m3"]
    assert left > 0.1 * s["volume_initial_m3"]  # a mu 0.1 flow on 30 deg leaves the 60 m plane
    assert [e["edge"] for e in s["volume_left_by_edge"]] == ["east"]
    assert s["volume_left_by_edge"][0]["volume_m3"] == pytest.approx(left, rel=1e-12)
    msg = [w for w in s["warnings"] if "left through the east edge" in w]
    assert len(msg) == 1 and f"{s['volume_left_by_edge'][0]['nodes']} nodes removed" in msg[0]
    assert abs(s["mass_balance_error"]) < 1e-12


def test_end_time_warning_and_cli_stderr(tmp_path):
    d = _d(end=0.5)  # still flowing at 0.5 s
    p = tmp_path / "s.toml"
    p.write_text(tomli_w.dumps(d))
    out = subprocess.run([sys.executable, "-m", "engine.cli", "run", str(p), "--out", str(tmp_path / "o"), "--quiet"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "warning: the run ended at end_time = 0.5 s before the flow came to rest" in out.stderr
    printed = json.loads(out.stdout)
    assert printed["volume_left_domain_m3"] == 0.0 and printed["stop_reason"] == "end_time"
    assert any("end_time" in w for w in printed["warnings"])
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["warnings"] == printed["warnings"]


@pytest.mark.parametrize("two_phase_fd,porosity", [(True, True), (True, False), (False, True)])
def test_instability_names_the_porosity_term_where_it_may_be_the_cause(two_phase_fd, porosity):
    """A non-finite state ends the run with NumericalInstability; in a two-phase SPH-FD run with
    the porosity term of eq. 4.53 on, the message says how to turn it off."""
    from types import SimpleNamespace

    import numpy as np

    from engine.errors import NumericalInstability
    from engine.solver import Numerics, Observer, Physics

    phys = Physics(g=9.81, rho=2000.0, rho_b=1000.0, rho_w=1000.0, law_id=0, law_params=np.zeros(4),
                   pore_model="fd" if two_phase_fd else "cosine", fd_porosity=porosity)
    obs = Observer(phys, Numerics(dim=2), 10.0, 1.0, None)
    n = 4
    P = SimpleNamespace(vol=np.ones(n), active=np.ones(n, bool), phase=np.array([0, 0, 1, 1], np.int8) if
                        two_phase_fd else None)
    rhs = SimpleNamespace(speed=np.ones(n), a=np.array([[0.0, 0.0]] * 3 + [[np.nan, 0.0]]), H=np.ones(n))
    with pytest.raises(NumericalInstability) as e:
        obs(P, rhs, 0.5, 7)
    assert "non-finite state at t = 0.5 s (step 7)" in str(e.value)
    assert ("porosity_source = false" in str(e.value)) == (two_phase_fd and porosity)
