"""Coulomb (frictional) masses: stopping, conservation, the energy bound, and holding at rest
(docs/model.md sections 2 and 9: friction never reverses a node within a step, which is how deposits
form; thesis eq. 2.101-2.102).

Units SI. Every test states what it compares with and the tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine.api import simulate_scenario
from engine.config import load_scenario
from engine.outputs import CollectingSink

G = 9.81


def scenario(slope=35.0, phi=30.0, thick=2.0, x=(2.0, 12.0), length=40.0, flat=60.0, radius=10.0,
             end=40.0, out=0.5, stop=1e-12, integrator=None, spacing=0.2, kind="incline_to_flat"):
    ter = {"kind": kind, "slope_deg": slope, "length": length, "cell": 0.25}
    if kind == "incline_to_flat":
        ter.update(flat_length=flat, transition_radius=radius)
    num = {"stop_ke_fraction": stop, "spacing": spacing}
    if integrator:
        num["integrator"] = integrator
    return load_scenario({
        "scenario": {"name": "coulomb", "end_time": end, "output_interval": out, "dimension": 1},
        "terrain": ter,
        "release": {"box": {"x": list(x), "thickness": thick}, "solid_fraction": 1.0},
        "model": {"rheology": {"law": "frictional", "phi_deg": phi}, "pore_pressure": {"model": "none"}},
        "numerics": num,
    })


def check_conservation_and_sanity(scene, rec, res, profiles):
    """Volume sum(M) + volume left = initial within 1e-10 relative; no NaN; no negative depth."""
    P = res.particles
    v0 = float(scene.vol.sum())
    v1 = float(P.vol[P.active].sum()) + res.volume_left_domain
    assert abs(v1 - v0) <= 1e-10 * v0, (v0, v1)
    for r in rec.rows:
        assert abs(r["volume_m3"] + 0.0 - v0) <= 1e-10 * v0 or res.volume_left_domain > 0
    for arr in (P.x, P.v, P.H, P.vol):
        assert np.all(np.isfinite(arr))
    assert np.all(P.H[P.active] >= 0.0)
    for p in profiles:
        assert np.all(np.isfinite(p["hn"])) and np.all(np.isfinite(p["speed"]))
        assert np.all(p["hn"] >= 0.0)
    for k in ("depth", "speed"):
        assert np.all(np.isfinite(rec.last[k])) and np.all(rec.last[k] >= 0.0)


def test_coulomb_mass_stops():
    """phi = 30 deg on a 35 deg incline (40 m, transition radius 10 m) to a 60 m flat, 1D, a
    10 m x 2 m release near the top: the mass slides down and deposits. The KE stop criterion
    (stop_ke_fraction 1e-12, i.e. only an exactly resting mass) is reached before end_time
    (40 s), every node is exactly at rest at the end (speeds 0, v = 0), the deposit lies on the
    flat beyond the transition, volume is conserved to 1e-10 relative, no NaN, no negative depth."""
    scn = scenario()
    sink = CollectingSink(grids=False)
    scene, rec, res, _ = simulate_scenario(scn, sink=sink)
    assert res.stopped_at_s is not None and res.stopped_at_s < scn.scenario.end_time, res.stopped_at_s
    P = res.particles
    assert np.all(P.v == 0.0), np.abs(P.v).max()
    assert sink.profiles[-1]["speed"].max() == 0.0
    assert rec.rows[-1]["kinetic_energy_j"] == 0.0
    assert max(r["max_speed"] for r in rec.rows) > 5.0  # it did slide
    assert P.x[:, 0].min() > 40.0 - 10.0  # all deposited past the start of the transition
    check_conservation_and_sanity(scene, rec, res, sink.profiles)


def energy_bounds(scene, profiles):
    """Per output: (max over nodes of speed - bound_i, KE - released energy), where
    bound_i = sqrt(2 g (Z0_i - Z_i)) + 2 sqrt(g h0_i) (a point mass's frictionless speed plus
    the most the column's pressure can add, Ritter's 2 c0 of a frictionless dam break) and
    the released energy of the mixture is sum M g (Z0 - Z) + 1/2 g sum M (cos_0 h_0 - cos h)
    (gravity plus the depth-integrated pressure's internal energy, P/H^2 = g cos^2 / 2)."""
    ter = scene.terrain
    x0 = np.column_stack([profiles[0]["x"], np.zeros(scene.n)])
    d0 = ter.sample(x0)
    Z0 = d0[:, 0]
    c0 = 1.0 / np.sqrt(1.0 + d0[:, 1] ** 2)
    h0 = profiles[0]["hn"]
    M = scene.vol
    out = []
    for p in profiles:
        X = np.column_stack([p["x"], np.zeros_like(p["x"])])
        d = ter.sample(X)
        c = 1.0 / np.sqrt(1.0 + d[:, 1] ** 2)
        drop = np.maximum(Z0 - d[:, 0], 0.0)
        node = float((p["speed"] - np.sqrt(2 * G * drop) - 2 * np.sqrt(G * h0)).max())
        ke = 0.5 * float(np.sum(M * p["speed"] ** 2))
        rel = float(np.sum(M * G * (Z0 - d[:, 0]))) + 0.5 * G * float(np.sum(M * (c0 * h0 - c * p["hn"])))
        out.append((p["t"], node, ke - rel, ke))
    return out


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(slope=st.floats(20.0, 45.0), phi=st.floats(5.0, 35.0), thick=st.floats(0.5, 3.0),
       integrator=st.sampled_from(["euler", "heun", "rk4"]))
def test_property_conservation_and_energy(slope, phi, thick, integrator):
    """Random slope (20-45 deg), friction (5-35 deg), thickness (0.5-3 m), integrator: volume
    conserved to 1e-10 relative, no NaN, no negative depth, and the mass never gains more than
    the frictionless bound: per node speed <= sqrt(2 g (Z0 - Z)) + 2 sqrt(g h0) + 0.05 m/s, and
    the kinetic energy <= the released gravitational + pressure energy + 1 % of the peak KE
    (+ 1e-9 J for a mass at rest). (The bare point-mass bound sqrt(2 g (Z0 - Z)) does not hold
    per node: the pressure of the collapsing column pushes the front nodes ahead of a sliding
    point mass, as in Ritter's solution, where the front moves at 2 c0 with no drop at all.)"""
    scn = scenario(slope=slope, phi=phi, thick=thick, x=(1.0, 6.0), length=20.0, flat=20.0, radius=5.0,
                   end=4.0, out=0.1, stop=0.0, integrator=integrator, spacing=0.25)
    sink = CollectingSink(grids=False)
    scene, rec, res, _ = simulate_scenario(scn, sink=sink)
    check_conservation_and_sanity(scene, rec, res, sink.profiles)
    rows = energy_bounds(scene, sink.profiles)
    peak = max(r[3] for r in rows)
    for t, node, excess, _ in rows:
        assert node <= 0.05, f"t = {t}: a node exceeds the frictionless bound by {node:.3f} m/s"
        assert excess <= 0.01 * peak + 1e-9, f"t = {t}: KE exceeds released energy by {excess:.4g} J"


def test_mass_below_friction_angle_never_moves():
    """Slope 20 deg < phi = 30 deg: a resting layer never moves, max displacement < 1e-9 m after
    2 s (stop_ke_fraction 0, so the run goes the full 2 s). The layer is thin, 0.05 m at spacing
    0.25 m: the depth-integrated pressure at the box's abrupt ends, about g h / (1.3 spacing)
    (1.5 m/s2 here), stays below the friction margin g (cos tan(phi) - sin) = 1.97 m/s2; a
    2 m block has an edge pressure 40 times larger and slumps at its ends, as it should."""
    scn = scenario(slope=20.0, phi=30.0, thick=0.05, x=(5.0, 15.0), length=30.0, end=2.0, out=0.5,
                   stop=0.0, spacing=0.25, kind="plane")
    sink = CollectingSink(grids=False)
    scene, rec, res, _ = simulate_scenario(scn, sink=sink)
    assert res.t == pytest.approx(2.0)
    disp = float(np.abs(res.particles.x - scene.x).max())
    assert disp < 1e-9, disp
    assert max(r["max_speed"] for r in rec.rows) == 0.0
    check_conservation_and_sanity(scene, rec, res, sink.profiles)


def test_friction_margin_premise():
    """The premise of the resting-layer test: the friction margin tan(30 deg) cos(20 deg) -
    sin(20 deg) exceeds the edge pressure estimate 0.05 / (1.3 * 0.25) (in units of g)."""
    margin = math.tan(math.radians(30)) * math.cos(math.radians(20)) - math.sin(math.radians(20))
    assert margin > 0.05 / (1.3 * 0.25)
