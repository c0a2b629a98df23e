"""Curvature of the path in the basal normal stress (section 2.3.6, thesis 4.8.4; issue 5).

A node moving at speed V along a concave circular transition of radius R presses on the bed
with g cos(theta) + V^2 / R instead of g cos(theta), so a frictional law gives a friction
larger by (g cos(theta) + V^2/R) / (g cos(theta)); asserted within 1 % at several points
of the arc and speeds. On a plane the centripetal term vanishes (ratio 1 to 1e-9, the round-off of the finite-difference Hessian).
Where the bed turns within the flow depth (r_c < h) the term is held at r_c = h (engine/rhs.py):
a frictionless layer plunging into a corner sharper than its depth stays under the fall's speed
and makes no energy.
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


def _plunge(radius):
    """A frictionless layer (mu = 0, no pore pressure) 15 m deep released at the top of a 75 deg
    incline of 30 m plan length that meets a flat in a corner of radius ``radius`` (1 m cells,
    289 nodes, 2D): the flow lands deeper than the corner's radius of curvature."""
    d = {"scenario": {"end_time": 6.0, "output_interval": 0.25, "dimension": 2},
         "terrain": {"kind": "incline_to_flat", "slope_deg": 75.0, "length": 30.0, "flat_length": 60.0,
                     "transition_radius": radius, "cell": 1.0, "width": 30.0},
         "release": {"box": {"x": [2.0, 12.0], "y": [-5.0, 5.0], "thickness": 15.0}, "solid_fraction": 1.0},
         "model": {"phases": 1, "rheology": {"law": "frictional", "mu": 0.0}, "pore_pressure": {"model": "none"}},
         "numerics": {"stop_ke_fraction": 0.0, "fidelity": "screening", "particles": 300}}
    scn = load_scenario(d)
    x_start = api.prepare(scn, build_scene(scn, None))[2].x.copy()  # the start the run begins from
    scene, rec, res, _ = api.simulate_scenario(scn)
    return scene.terrain, x_start, rec, res


def _energy(ter, x, v, vol):
    """sum vol (|V|^2 / 2 + g Z): the bed-parallel kinetic and the potential energy per density."""
    d = ter.sample(x)
    vz = v[:, 0] * d[:, 1] + v[:, 1] * d[:, 2]
    return float((vol * (0.5 * (v[:, 0] ** 2 + v[:, 1] ** 2 + vz ** 2) + G * d[:, 0])).sum())


@pytest.mark.parametrize("radius", [0.0, 2.0])
def test_a_corner_sharper_than_the_depth_creates_no_energy(radius):
    """Frictionless, so energy can only be exchanged, never made: no node is faster than a fall
    from the top of the release through its whole vertical depth, V <= sqrt(2 g (dZ + H0))
    (dZ = 30 tan 75 - 2 tan 75 = 104.5 m, H0 = 15 / cos 75 = 58 m: 56.5 m/s), and the kinetic plus
    potential energy at 6 s is at most the start's potential energy plus the layer's pressure
    head sum vol g H0 (the most the pressure can turn into motion). The corner's Hessian (central
    differences on 1 m cells) gives the path a radius of curvature of 0.5-5 m under a layer 15 m
    deep (normal); there the centripetal term of g_p and of the driving gravity fed back on
    itself (speed -> v^T Hess v -> g_p -> pressure gradient -> speed) and threw nodes to 213 m/s
    (radius 0) and 315 m/s (radius 2) before the shallow-flow limit r_c >= h (engine/rhs.py);
    with it, measured 48.2 and 46.3 m/s. The speed is read at every output (0.25 s)."""
    ter, x0, rec, res = _plunge(radius)
    P = res.particles
    th = math.radians(75.0)
    dz = math.tan(th) * (30.0 - 2.0)
    h0 = 15.0 / math.cos(th)
    vmax = max(r["max_speed"] for r in rec.rows)  # every 0.25 s
    bound = math.sqrt(2.0 * G * (dz + h0))
    assert vmax <= bound, (vmax, bound)
    act = P.active
    e_end = _energy(ter, P.x[act], P.v[act], P.vol[act])
    e_start = _energy(ter, x0, np.zeros_like(x0), P.vol) + G * h0 * float(P.vol.sum())
    assert e_end <= e_start, (e_end, e_start)
