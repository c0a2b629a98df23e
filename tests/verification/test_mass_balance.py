"""Volumes and mass balance in summary.json count every phase and the free water from the start
(engine/api.py:summary_of).

A two-phase dam break with ``release.fluid_depth = 6`` m of free water over a 4 m release
(porosity 0.4): the volume at t = 0 is the solid (1 - n) h A, the pore water n h A and the
free water 6 A, i.e. 100 m3 per metre of width for a 10 m reservoir (not the release's 40);
it is conserved per phase, so the mixture's and each phase's mass balance vanish to 1e-9.
With entrainment (a two-phase run on an erodible slope) the balance counts the bed taken:
final + left - initial - entrained, per phase and for the mixture, again to 1e-9.
"""

from __future__ import annotations

import pytest

from engine import api
from engine.config import load_scenario


def _two_phase(fluid_depth=6.0, erosion=None, slope=0.0, end=1.0, walls=True):
    d = {
        "scenario": {"name": "free-water", "end_time": end, "output_interval": 0.5, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": slope, "length": 60.0, "cell": 0.25, "end_walls": walls},
        "release": {"box": {"x": [0.0, 10.0], "thickness": 4.0}, "solid_fraction": 0.6,
                    "fluid_depth": fluid_depth},
        "material": {"rho_s": 2500.0, "rho_w": 1000.0},
        "model": {"phases": 2, "rheology": {"law": "voellmy", "phi_deg": 20.0, "xi": 500.0},
                  "fluid_rheology": {"law": "newtonian", "mu": 1e-3},
                  "interaction": {"law": "anderson_jackson", "V_T": 1e-3, "m": 1.0},
                  "pore_pressure": {"model": "none"}},
        "numerics": {"spacing": 0.1, "stop_ke_fraction": 0.0},
    }
    if erosion:
        d["model"]["erosion"] = erosion
        d["zones"] = {"erodible_depth": [{"x": [10.0, 50.0], "thickness": 0.2}]}
    scn = load_scenario(d)
    scene, rec, res, choice = api.simulate_scenario(scn)
    return api.summary_of(scn, scene, rec, res, choice)


def test_free_water_counts_from_the_start():
    s = _two_phase()
    # plan area 10 m x 1 m; vertical = normal depths on the flat
    assert s["volume_initial_m3"] == pytest.approx(0.6 * 4 * 10 + 0.4 * 4 * 10 + 6 * 10, rel=1e-9)
    assert s["phases"]["solid"]["volume_initial_m3"] == pytest.approx(24.0, rel=1e-9)
    assert s["phases"]["fluid"]["volume_initial_m3"] == pytest.approx(16.0 + 60.0, rel=1e-9)
    assert abs(s["mass_balance_error"]) <= 1e-9
    for ph in ("solid", "fluid"):
        assert abs(s["phases"][ph]["mass_balance_error"]) <= 1e-9


def test_balance_with_entrainment_per_phase():
    s = _two_phase(fluid_depth=1.0, erosion={"law": "hungr", "E_s": 0.01}, slope=25.0, end=3.0,
                   walls=False)
    assert s["volume_eroded_m3"] > 0.05  # it did entrain
    assert s["phases"]["solid"]["volume_entrained_m3"] > 0 and s["phases"]["fluid"]["volume_entrained_m3"] > 0
    assert abs(s["mass_balance_error"]) <= 1e-9
    for ph in ("solid", "fluid"):
        assert abs(s["phases"][ph]["mass_balance_error"]) <= 1e-9
