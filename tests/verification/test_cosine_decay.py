"""Quarter-cosine pore-pressure decay of a static layer (docs/model.md section 6.1; thesis eq. 4.55-4.64).

A 1D layer exactly spanning a horizontal bed of length L = 20 m with end walls (so it cannot
spread), h = 1 m normal, solid fraction 0.6 (saturated: rho' = rho - rho_w), liquefied at the
start (p_rel = 1), ``pore_pressure = {model = "cosine", c_v = 0.5}``, frictional phi = 30 deg.
With dh/dt = 0, d(dp_b)/dt = -beta dp_b, so

    dp_b(t) = dp_b(0) exp(-beta t),   beta = pi^2 c_v / (4 h^2) = 1.2337 1/s,

three e-folds in 2.43 s. Checked every 0.1 s to t = 3 s at every node.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.api import simulate_scenario
from engine.config import load_scenario
from engine.outputs import CollectingSink

L, H, C_V = 20.0, 1.0, 0.5
BETA = math.pi ** 2 * C_V / (4 * H ** 2)
T_END = 3.0 / BETA + 0.1  # a little beyond three e-folds


@pytest.fixture(scope="module")
def run():
    scn = load_scenario({
        "scenario": {"name": "cosine_decay", "end_time": T_END, "output_interval": 0.1, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 0.0, "length": L, "cell": 0.1, "end_walls": True},
        "release": {"box": {"x": [0.0, L], "thickness": H}, "solid_fraction": 0.6, "p_rel": 1.0},
        "model": {"rheology": {"law": "frictional", "phi_deg": 30.0},
                  "pore_pressure": {"model": "cosine", "c_v": C_V}},
        "numerics": {"stop_ke_fraction": 0.0},
    })
    sink = CollectingSink(grids=False)
    scene, _, res, choice = simulate_scenario(scn, sink=sink)
    assert choice["pore_pressure"] == "cosine"
    return scene, sink, res


def test_initial_pressure_is_liquefied(run):
    """dp_b(0) = p_rel rho' g h cos = (rho - rho_w) g h at every node, within 1e-12 relative."""
    scene, sink, _ = run
    rho = 0.6 * 2650.0 + 0.4 * 1000.0
    p0 = sink.profiles[0]["pb"]
    np.testing.assert_allclose(p0, (rho - 1000.0) * 9.81 * H, rtol=1e-12)


def test_layer_stays_put(run):
    """The premise dh/dt = 0: the normal depth stays within 0.5 % of h = 1 m at every node and
    output, and no node moves by more than 1 % of the spacing."""
    scene, sink, res = run
    for p in sink.profiles:
        assert np.all(np.abs(p["hn"] - H) < 0.005 * H), (p["t"], p["hn"].min(), p["hn"].max())
    assert np.abs(res.particles.x[:, 0] - scene.x[:, 0]).max() < 0.01 * scene.spacing


def test_decays_exponentially_at_beta(run):
    """dp_b(t) / dp_b(0) = exp(-beta t), beta = pi^2 c_v / (4 h^2) with the layer's thickness
    h = 1 m, within 1 % (relative to exp(-beta t)) at every node and output up to three
    e-folds (beta t <= 3)."""
    _, sink, _ = run
    p0 = sink.profiles[0]["pb"]
    checked = [p for p in sink.profiles if BETA * p["t"] <= 3.0 + 1e-9]
    assert len(checked) >= 10 and BETA * checked[-1]["t"] > 2.5  # the outputs span the three e-folds
    for p in checked:
        ex = math.exp(-BETA * p["t"])
        err = float(np.abs(p["pb"] / p0 / ex - 1.0).max())
        assert err < 0.01, f"t = {p['t']:.2f} s (beta t = {BETA * p['t']:.2f}): relative error {err:.3%}"


def test_decay_rate_matches_engine_depth(run):
    """The cosine update itself: with the depth h_e the engine carries (its SPH depth of the
    layer), dp_b(t) / dp_b(0) = exp(-pi^2 c_v t / (4 h_e^2)) within 0.1 % up to beta t = 3."""
    _, sink, _ = run
    p0 = sink.profiles[0]["pb"]
    checked = [p for p in sink.profiles[1:] if BETA * p["t"] <= 3.0 + 1e-9]
    assert len(checked) >= 10
    for p in checked:
        h_e = p["hn"]
        ex = np.exp(-math.pi ** 2 * C_V * p["t"] / (4 * h_e ** 2))
        err = float(np.abs(p["pb"] / p0 / ex - 1.0).max())
        assert err < 1e-3, (p["t"], err, h_e.mean())
