"""The thesis dam break (section 5.2, Figure 5-5) at the shipped scenario settings.

The thesis reports (fronts along the channel from its upstream end, x = 0, at t = 2 s):
one-phase granular runout ~28 m; two-phase solid runout ~31 m at low permeability
(V_T = 0.01 m/s) and ~36 m at high permeability (V_T = 0.75 m/s). Each is asserted within
15 %. At low permeability the solid and fluid fronts coincide (within 5 % at every output
time); at high permeability the fluid outruns the solid (its front at least 20 % beyond the
solid's at the end).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from engine.api import simulate_scenario, summary_of
from engine.config import load_scenario

SCEN = Path(__file__).resolve().parents[2] / "scenarios"

THESIS = {"one": 28.0, "low": 31.0, "high": 36.0}
FILES = {"one": "dam_break_one_phase_granular", "low": "dam_break_two_phase_low_permeability",
         "high": "dam_break_two_phase_high_permeability"}


@pytest.fixture(scope="module")
def runs():
    out = {}
    for k, f in FILES.items():
        scn = load_scenario(SCEN / f"{f}.toml")
        scene, rec, res, choice = simulate_scenario(scn)
        out[k] = (scn, rec, summary_of(scn, scene, rec, res, choice))
    return out


def test_one_phase_granular_runout(runs):
    """One-phase granular (4 m dry, phi 1 deg, xi 100): runout from x = 0 at 2 s ~28 m, +-15 %."""
    _, rec, s = runs["one"]
    assert s["model"]["phases"] == 1
    r = s["runout_m"]
    assert r == pytest.approx(rec.rows[-1]["front_distance"], abs=1e-9)
    assert abs(r - THESIS["one"]) <= 0.15 * THESIS["one"], f"one-phase runout {r:.2f} m vs thesis 28 m"


@pytest.mark.parametrize("case", ["low", "high"])
def test_two_phase_solid_runout(runs, case):
    """Two-phase solid runout (solid-depth front from x = 0 at 2 s): ~31 m (low permeability),
    ~36 m (high permeability), each within 15 % of the thesis."""
    _, rec, s = runs[case]
    assert s["model"]["phases"] == 2
    r = s["phases"]["solid"]["runout_m"]
    assert r == pytest.approx(rec.rows[-1]["solid_front_distance"], abs=1e-9)
    ref = THESIS[case]
    assert abs(r - ref) <= 0.15 * ref, f"{case} permeability: solid runout {r:.2f} m vs thesis {ref} m " \
                                       f"({r / ref - 1:+.1%})"


def test_low_permeability_fronts_coincide(runs):
    """V_T = 0.01 m/s: solid and fluid fronts (from x = 0) within 5 % at every output time."""
    _, rec, _ = runs["low"]
    assert len(rec.rows) >= 20
    for r in rec.rows:
        s, f = r["solid_front_distance"], r["fluid_front_distance"]
        assert abs(s - f) <= 0.05 * max(s, f), f"t = {r['t']:.1f} s: solid {s:.2f} m, fluid {f:.2f} m"


def test_high_permeability_fluid_outruns_solid(runs):
    """V_T = 0.75 m/s: at 2 s the fluid runout is at least 1.2 x the solid's (both from x = 0)."""
    _, rec, s = runs["high"]
    rs = s["phases"]["solid"]["runout_m"]
    rf = s["phases"]["fluid"]["runout_m"]
    assert rf >= 1.2 * rs, f"fluid runout {rf:.2f} m vs solid {rs:.2f} m (ratio {rf / rs:.3f})"
