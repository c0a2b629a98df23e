"""Curvature of the path in the basal normal stress (section 2.3.6, thesis 4.8.4; issue 5).

A node moving at speed V along a concave circular transition of radius R presses on the bed
with g cos(theta) + V^2 / R instead of g cos(theta), so a frictional law gives a friction
larger by (g cos(theta) + V^2/R) / (g cos(theta)); asserted within 1 % at several points
of the arc and speeds. On a plane the centripetal term vanishes (ratio 1 to 1e-9, the round-off of the finite-difference Hessian).
"""

import math

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario
from engine.rhs import Rhs, terrain_friction
from engine.scene import build_scene

G = 9.81


def _friction(kind, xs, V, curvature, R=50.0):
    terrain = {"kind": kind, "slope_deg": 30.0, "length": 100.0, "flat_length": 100.0,
               "transition_radius": R, "cell": 0.1}
    scn = load_scenario({"scenario": {"end_time": 1.0, "dimension": 1}, "terrain": terrain,
                         "release": {"box": {"x": [1.0, 3.0], "thickness": 1.0}, "solid_fraction": 1.0},
                         "model": {"rheology": {"law": "frictional", "mu": 0.5}, "curvature": curvature,
                                   "pore_pressure": {"model": "none"}}})
    scene = build_scene(scn, None)
    phys, num, P, _ = api.prepare(scn, scene)
    ter = scene.terrain
    n = len(xs)
    x = np.column_stack([xs, np.zeros(n)])
    d = ter.sample(x)
    cos = 1.0 / np.sqrt(1.0 + d[:, 1] ** 2)
    v = np.column_stack([V * cos, np.zeros(n)])  # plan velocity of bed speed V down the path
    H = np.full(n, 1.0)
    e = Rhs(n, np.zeros((n, 2)), np.zeros(n), np.zeros(n), False)
    law_ids, params2, rho_f = phys.laws()
    terrain_friction(ter.derivs, ter.x0, ter.y0, ter.dx, ter.dy, x, v, H, np.zeros(n), np.ones(n, np.bool_),
                     G, curvature, law_ids, params2, rho_f, np.zeros(n, np.int8), np.zeros(n), 1000.0,
                     np.zeros((1, 1), np.int8), e.gp, e.fg, e.f, e.hn, e.cos, e.speed, e.grad, e.gn, e.drained)
    return e.f, cos, e.speed


@pytest.mark.parametrize("V", [5.0, 15.0, 30.0])
def test_concave_transition_increases_friction(V):
    R = 50.0
    th = math.radians(30.0)
    # the arc spans plan x in [100 - R tan(th/2) cos(th), 100 + R tan(th/2)]
    xa, xb = 100 - R * math.tan(th / 2) * math.cos(th), 100 + R * math.tan(th / 2)
    xs = np.linspace(xa + 2.0, xb - 2.0, 7)
    f_on, cos, speed = _friction("incline_to_flat", xs, V, True, R)
    f_off, _, _ = _friction("incline_to_flat", xs, V, False, R)
    assert np.allclose(speed, V, rtol=1e-9)
    expected = (G * cos + V ** 2 / R) / (G * cos)
    assert np.all(np.abs(f_on / f_off / expected - 1.0) < 0.01), (f_on / f_off, expected)


def test_plane_has_no_centripetal_term():
    xs = np.linspace(10.0, 90.0, 9)
    f_on, _, _ = _friction("plane", xs, 20.0, True)
    f_off, _, _ = _friction("plane", xs, 20.0, False)
    assert np.allclose(f_on, f_off, rtol=1e-9, atol=0)
