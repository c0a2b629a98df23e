"""The Trondheim flume with drainage rack (thesis 5.3; issue 4).

Observed runouts from the start of the deposition area: 2.86 m (no obstacle), 2.08 m (solid
plate), 1.61 m (rack). Over a drained rack the total basal pore pressure vanishes, so the
relative basal excess is -rho_w / (rho - rho_w) = -1000 / 1050 = -0.952 (thesis eq. 5.4).
Asserted: the rack stops the flow shortest (rack < plate and rack < none, by more than 10 %)
and the relative basal excess over the rack within 0.05 of -0.952. The one-phase rack runout
is 1.08 m, 33 % short of 1.61 m, since the gridding no longer counts isolated nodes beyond the
deposit as reached (a node alone in the 2.2 m wide deposition area is 1-2 mm of material, below
the 2 mm threshold); the two-phase runs of the thesis are the ones to compare with 1.61 m. The one-phase model does not separate the plate from no obstacle: their
runouts (1.9-2.0 m) move by +-3 % under changes that should not matter (numerics.cfl 0.24 /
0.25 / 0.26 gave 1.91 / 1.92 / 1.99 m without obstacle; the Verlet skin 0.19 / 0.21 gave
1.89 / 1.93 m), so their order is not asserted; the observed 2.86 > 2.08 m is for the
two-phase runs of the thesis.
"""

from pathlib import Path

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario

SCEN = Path(__file__).parent.parent.parent / "scenarios"


def _run(case):
    scn = load_scenario(SCEN / f"trondheim_flume_{case}.toml")
    scene, rec, res, choice = api.simulate_scenario(scn, SCEN)
    summary = api.summary_of(scn, scene, rec, res, choice)
    return scene, rec, summary, choice


@pytest.fixture(scope="module")
def runs():
    return {c: _run(c) for c in ("none", "plate", "rack")}


@pytest.mark.slow
def test_runout_order_and_rack_runout(runs):
    ro = {c: runs[c][2]["runout_m"] for c in runs}
    assert ro["rack"] < 0.9 * ro["plate"] and ro["rack"] < 0.9 * ro["none"], ro
    assert runs["rack"][3]["pore_pressure"] == "fd"
    for c in runs:
        assert abs(runs[c][2]["mass_balance_error"]) < 1e-12


@pytest.mark.slow
def test_relative_pore_pressure_over_the_rack(runs):
    scene, rec, summary, _ = runs["rack"]
    xs, ys = scene.terrain.cell_centres()
    X, Y = np.meshgrid(xs, ys)
    foot = (X > 5.2) & (X < 5.8) & (np.abs(Y) < 0.15) & (rec.last["depth"] > 2e-3)
    assert foot.sum() > 10
    p_rel = np.median(rec.last["p_rel"][foot])
    assert abs(p_rel - (-1000.0 / 1050.0)) <= 0.05, p_rel
    # and the rack holds a deposit thicker than the plate's
    foot_all = (X > 5.2) & (X < 5.8) & (np.abs(Y) < 0.15)
    assert rec.last["depth"][foot_all].max() > runs["plate"][1].last["depth"][foot_all].max()
