"""Steady uniform Voellmy flow on an inclined plane (docs/model.md sections 2 and 4; thesis eq. 2.99).

A 1D profile of a wide 30 deg plane: a 300 m long block, h = 1 m normal to the bed,
``voellmy`` with mu = 0.2, xi = 500 m/s2, solid fraction 1, no pore pressure, no curvature.
Away from the ends' rarefactions the block stays uniform, and its bed speed u obeys
du/dt = g (sin - mu cos) - g u^2 / (xi h), so from rest

    u(t) = u_eq tanh(a t / u_eq),  a = g (sin(theta) - mu cos(theta)),
    u_eq = sqrt(xi h (sin(theta) - mu cos(theta))) = 12.78 m/s.

The speed measured is the solver's bed speed |V| = sqrt(|v|^2 + (v.gradZ)^2) (snapshot
``speed``), averaged over the middle 20 % of the nodes (sorted by x), recorded every 0.5 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.api import simulate_scenario
from engine.config import load_scenario
from engine.outputs import CollectingSink

G = 9.81
THETA = math.radians(30.0)
MU, XI, H = 0.2, 500.0, 1.0
A = G * (math.sin(THETA) - MU * math.cos(THETA))
U_EQ = math.sqrt(XI * H * (math.sin(THETA) - MU * math.cos(THETA)))
T_END = 20.0


def middle(profile: dict, frac: float = 0.2) -> np.ndarray:
    """Indices of the middle ``frac`` of the nodes, ordered by x."""
    o = np.argsort(profile["x"])
    n = o.size
    return o[int(n * (0.5 - frac / 2)):int(n * (0.5 + frac / 2))]


@pytest.fixture(scope="module")
def run():
    scn = load_scenario({
        "scenario": {"name": "voellmy_steady", "end_time": T_END, "output_interval": 0.5, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 30.0, "length": 700.0, "cell": 1.0},
        "release": {"box": {"x": [10.0, 310.0], "thickness": H}, "solid_fraction": 1.0},
        "model": {"rheology": {"law": "voellmy", "mu": MU, "xi": XI}, "pore_pressure": {"model": "none"},
                  "curvature": False},
        "numerics": {"stop_ke_fraction": 0.0},
    })
    sink = CollectingSink(grids=False)
    simulate_scenario(scn, sink=sink)
    out = []
    for p in sink.profiles:
        m = middle(p)
        out.append((p["t"], p["speed"][m], p["hn"][m]))
    return out


def _at(run, t):
    return min(run, key=lambda r: abs(r[0] - t))


def test_middle_stays_uniform(run):
    """Closed form premise: in the middle 20 % of the block the normal depth stays h = 1 m
    within 1 % and the node speeds agree with each other within 0.1 % at every output."""
    for t, s, h in run:
        assert np.all(np.abs(h - H) < 0.01 * H), (t, h.min(), h.max())
        if t > 0:
            assert s.max() - s.min() < 1e-3 * s.mean(), (t, s.min(), s.max())


@pytest.mark.parametrize("t", [1.0, 2.0, 4.0, 8.0, T_END])
def test_speed_follows_tanh(run, t):
    """u(t) = u_eq tanh(a t / u_eq) within 3 % at t = 1, 2, 4, 8 s and at the end (20 s)."""
    tt, s, _ = _at(run, t)
    assert abs(tt - t) < 1e-6
    ex = U_EQ * math.tanh(A * tt / U_EQ)
    u = float(s.mean())
    assert abs(u - ex) / ex < 0.03, f"t = {tt}: u = {u:.4f}, closed form {ex:.4f} m/s"


def test_reaches_equilibrium_speed(run):
    """At the end (20 s = 5 time constants u_eq/a) u = u_eq = sqrt(xi h (sin - mu cos)) =
    12.78 m/s within 2 %, and it has settled: the change over the last 2 s is < 0.5 %."""
    t, s, _ = run[-1]
    u = float(s.mean())
    assert abs(u - U_EQ) / U_EQ < 0.02, f"u = {u:.4f} vs u_eq = {U_EQ:.4f} m/s"
    _, s2, _ = _at(run, t - 2.0)
    assert abs(u - float(s2.mean())) / U_EQ < 0.005
