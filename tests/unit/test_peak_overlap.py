"""The peak rasters gridded beside the time loop (``Recorder.overlap``) against the same run
gridded in line: the same steps, stop time and stop reason, and the same rasters bit for bit
(the second thread works on copies of the step's state, and the footprint the stop rule reads is
the one through the step before in both modes). Forced on here whatever the machine's cores and
the run's size (``OVERLAP_MIN_NODES``), so the threaded path is what runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from engine import api, outputs
from engine.config import load_scenario, read_toml

SCEN = Path(__file__).resolve().parent.parent.parent / "scenarios"


def _run(name, fidelity, end_time):
    d = read_toml(SCEN / name)
    d.setdefault("numerics", {})["fidelity"] = fidelity
    d["scenario"]["end_time"] = end_time
    d.setdefault("report", {}).update({"quicklook": False, "snapshots": False})
    _, rec, res, _ = api.simulate_scenario(load_scenario(d), SCEN)
    return rec, res


@pytest.mark.parametrize("name, fidelity, end_time", [
    ("incline_voellmy.toml", "screening", 200.0),  # stops by energy_and_front before end_time
    ("yu_tung_road_like.toml", "screening", 12.0),  # two phases, pore pressure, entrainment
    ("johnsons_landing_like_thesis.toml", "screening", 10.0),  # a wall: ghost pairs
])
def test_gridding_beside_the_time_loop_changes_nothing(monkeypatch, name, fidelity, end_time):
    monkeypatch.setattr(outputs, "cores", lambda: 64)
    monkeypatch.setattr(outputs, "OVERLAP_MIN_NODES", 0)
    on, r_on = _run(name, fidelity, end_time)
    assert on.overlap is True
    monkeypatch.setattr(outputs, "OVERLAP_MIN_NODES", 10**9)
    off, r_off = _run(name, fidelity, end_time)
    assert off.overlap is False
    assert (r_on.n_steps, r_on.t, r_on.stop_reason) == (r_off.n_steps, r_off.t, r_off.stop_reason)
    if name.startswith("incline"):
        assert r_on.stop_reason == "stopped"  # the stop rule read the footprint on both paths
    for key in ("max_depth", "max_speed", "max_pb", "max_p_rel"):
        assert np.array_equal(getattr(on, key), getattr(off, key)), key
    assert on.footprint_cells() == off.footprint_cells() > 0
    assert [r["front_x"] for r in on.rows] == [r["front_x"] for r in off.rows]
