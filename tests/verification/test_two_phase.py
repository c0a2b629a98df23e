"""Verification of the two-phase model (docs/model.md section 3; engine/twophase.py).

* the pairwise shared-inertia exponential drag exchange conserves momentum to round-off;
* for uniform fields it relaxes the relative velocity at the closed-form rate
  ``1/tau = C (1/((1-n) rho_s) + 1/(n rho_w))`` and is stable for any stiffness;
* stiff drag (V_T = 1e-6 m/s) runs at the normal (CFL) time step;
* limits: very stiff drag -> the phases move together as the one-phase saturated mixture;
  a negligible fluid -> the one-phase dry result;
* ``phases = "auto"`` picks one phase where the drag relaxation time is far below the
  propagation time, two where there is free fluid or weak drag;
* bad two-phase input raises ``ScenarioError`` naming the key.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario
from engine.errors import ScenarioError
from engine.interaction import drag_coeff
from engine.rhs import model_for
from engine.scene import build_scene
from engine.substeps import Drag

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"

RHO_S, RHO_W = 2500.0, 1000.0


# --------------------------------------------------------------------------- helpers
def _layer(V_T: float, length: float = 60.0, spacing: float = 0.25, thickness: float = 2.0,
           solid_fraction: float = 0.4) -> dict:
    """A uniform two-phase layer covering a flat 1D plane with end walls."""
    return {
        "scenario": {"name": "layer", "end_time": 1.0, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 0.0, "length": length, "cell": spacing,
                    "end_walls": True},
        "release": {"box": {"x": [0.0, length], "thickness": thickness},
                    "solid_fraction": solid_fraction},
        "material": {"rho_s": RHO_S, "rho_w": RHO_W},
        "model": {"phases": 2, "rheology": {"law": "voellmy", "phi_deg": 1.0, "xi": 100.0},
                  "fluid_rheology": {"law": "newtonian", "mu": 1e-3},
                  "interaction": {"law": "anderson_jackson", "V_T": V_T, "m": 1.0},
                  "pore_pressure": {"model": "none"}},
        "numerics": {"spacing": spacing, "smoothing": "constant"},
    }


def _state(d: dict):
    """(scene, phys, num, P, e) after api.prepare and one evaluation of the model (as the
    time loop's stage 1); ``e`` carries the stage's fields and the drag sub-step."""
    scn = load_scenario(d)
    scene = build_scene(scn, None)
    phys, num, P, choice = api.prepare(scn, scene)
    assert choice["phases"] == 2 and P.phase is not None
    model = model_for(P, scene.terrain, scene.walls, phys, num)
    model.prepare(P, 1)
    rhs = model.evaluate(P, P.x, P.v, model.stages[0])
    model.accept(P, rhs)
    rhs.drag = Drag(model, phys, num)
    return scene, phys, num, P, rhs


def _drag(P, e, dt):
    """One drag sub-step of the time loop over dt (returns the net impulse, round-off)."""
    e.drag(P, e, None, dt)
    return e.drag.last_impulse


def _momentum(P, phys) -> np.ndarray:
    rho_a = np.where(P.phase == 0, phys.rho_s, phys.rho_w)
    return (rho_a * P.vol)[:, None] * P.v


def _base(name: str = "dam_break_two_phase_low_permeability") -> dict:
    import tomllib

    return tomllib.loads((SCEN / f"{name}.toml").read_text())


def _with(d: dict, **mods) -> dict:
    """Copy of scenario dict ``d`` with ``section__key=value`` set (None removes the key)."""
    d = copy.deepcopy(d)
    for k, v in mods.items():
        sec, key = k.split("__", 1)
        d.setdefault(sec, {})
        if v is None:
            d[sec].pop(key, None)
        else:
            d[sec][key] = v
    return d


def _run(d: dict):
    return api.simulate_scenario(load_scenario(d))


ONE_PHASE = dict(model__phases=1, model__interaction=None, model__fluid_rheology=None)


# --------------------------------------------------------------------------- 1. conservation
@pytest.mark.parametrize("V_T", [1e-6, 1e-2, 10.0])
@pytest.mark.parametrize("dt", [1e-3, 0.05])
def test_drag_step_conserves_momentum(V_T, dt):
    """The drag step alone exchanges momentum equal and opposite between the phases:
    sum_a sum_i rho_a M_i v_i is unchanged to 1e-12 relative (to sum |rho_a M v|), for
    random nodal velocities, V_T = 1e-6, 1e-2, 10 m/s and dt = 1e-3, 0.05 s. The step must
    also change the velocities (it is not a no-op)."""
    scene, phys, num, P, e = _state(_layer(V_T, length=20.0))
    rng = np.random.default_rng(12345)
    P.v = np.zeros_like(P.v)
    P.v[:, 0] = rng.normal(0.0, 3.0, P.n)
    v_before = P.v.copy()
    p0 = _momentum(P, phys)
    scale = float(np.abs(p0).sum())
    _drag(P, e, dt)
    p1 = _momentum(P, phys)
    assert np.all(np.isfinite(P.v))
    err = float(np.abs(p1.sum(axis=0) - p0.sum(axis=0)).max()) / scale
    assert err <= 1e-12, f"momentum changed by {err:.3e} (relative) in one drag step"
    assert np.abs(P.v - v_before).max() > 1e-6, "the drag step did not change the velocities"


# --------------------------------------------------------------------------- 2. relaxation rate
def _relax(V_T: float, dt: float, nsteps: int, u0: float = 1.0):
    scene, phys, num, P, e = _state(_layer(V_T))
    Ns = scene.n
    P.v = np.zeros_like(P.v)
    P.v[Ns:, 0] = u0  # fluid nodes (the second half) at u0, solid at rest
    p0 = _momentum(P, phys).sum(axis=0)
    scale = float(np.abs(_momentum(P, phys)).sum())
    ws, perr = [], []
    for _ in range(nsteps):
        _drag(P, e, dt)
        ws.append(P.v[Ns:, 0] - P.v[:Ns, 0])  # co-located fluid - solid nodes
        perr.append(float(np.abs(_momentum(P, phys).sum(axis=0) - p0).max()) / scale)
    return scene, phys, P, np.array(ws), np.array(perr)


def test_drag_relaxes_at_closed_form_rate():
    """Uniform layer (porosity n = 0.6, V_T = 0.01 m/s, flat, end walls), solid at rest,
    fluid at u0: after k steps of dt the relative velocity is
    ``u0 exp(-k dt / tau)``, ``1/tau = C (1/((1-n) rho_s) + 1/(n rho_w))``, C =
    drag_coeff(anderson_jackson, n). Asserted within 1e-6 relative on the interior nodes
    (more than 12 m = 48 nodes from either end: the end nodes have fewer partners, so their
    rate differs, and that difference spreads inwards by one kernel support (3 nodes) per
    step; 10 steps reach 30 nodes). The mixture momentum stays constant to 1e-12."""
    n = 0.6
    scn = load_scenario(_layer(0.01))
    from engine.law_params import DRAG

    law = DRAG["anderson_jackson"]
    params = DRAG.pack(scn.model.interaction, RHO_S, RHO_W, 9.81)
    C = float(drag_coeff(law.law_id, n, params))
    rate = C * (1.0 / ((1 - n) * RHO_S) + 1.0 / (n * RHO_W))
    dt = 0.1 / rate
    nsteps = 10
    scene, phys, P, ws, perr = _relax(0.01, dt, nsteps)
    xs = P.x[:scene.n, 0]
    inner = (xs > 12.0) & (xs < 48.0)
    assert inner.sum() > 100
    k = np.arange(1, nsteps + 1)[:, None]
    exact = np.exp(-k * dt * rate)
    rel = np.abs(ws[:, inner] / exact - 1.0)
    measured_rate = -np.log(ws[-1, inner].mean()) / (nsteps * dt)
    assert perr.max() <= 1e-12, f"mixture momentum drifted by {perr.max():.3e}"
    assert rel.max() <= 1e-6, (
        f"relative velocity off the closed form by {rel.max():.3e} (relative); measured rate "
        f"{measured_rate:.6g} 1/s vs 1/tau = {rate:.6g} 1/s ({measured_rate / rate - 1:+.3e})")


def test_drag_relaxation_is_exponential_in_the_interior():
    """The discrete update itself is an exact exponential for a uniform field: on the
    interior nodes the per-step decay factor w_{k+1}/w_k is the same at every step and
    every node to 1e-9 (relative)."""
    scene, phys, P, ws, perr = _relax(0.01, 1e-4, 10)
    xs = P.x[:scene.n, 0]
    inner = (xs > 12.0) & (xs < 48.0)
    f = ws[1:, inner] / ws[:-1, inner]
    assert np.all(np.isfinite(f))
    assert np.ptp(f) <= 1e-9 * f.mean(), f"decay factor varies by {np.ptp(f):.3e}"
    assert f.mean() < 1.0


@pytest.mark.parametrize("V_T", [1e-6, 1e-4, 1e-2, 1.0, 10.0])
def test_drag_step_is_stable_for_any_stiffness(V_T):
    """With dt = 0.05 s (up to ~1e8 relaxation times for V_T = 1e-6) and 20 steps: no NaN,
    velocities stay within [0, u0] (the pairwise exchange is convex: no overshoot, the
    stability criterion), the largest |w| over the nodes never grows, the mixture momentum is conserved to 1e-12, and the
    relative velocity of co-located nodes does not swing past zero: near the layer's ends a solid
    node and its co-located fluid node have different partners (truncated kernel support), so
    once both have relaxed to their own partners' mean their difference may cross zero by a
    small amount, which then diffuses inward; bounded by 1 % of u0 (measured: 0.45 %)."""
    u0 = 1.0
    scene, phys, P, ws, perr = _relax(V_T, 0.05, 20, u0)
    assert np.all(np.isfinite(ws)) and np.all(np.isfinite(P.v))
    assert ws.min() >= -0.01 * u0, f"end nodes: relative velocity crossed zero by {ws.min():.3e}"
    wmax = np.abs(ws).max(axis=1)
    assert np.all(wmax[1:] <= wmax[:-1] + 1e-12 * u0)  # the largest |w| never grows
    assert P.v[:, 0].min() >= -1e-12 and P.v[:, 0].max() <= u0 * (1 + 1e-12)
    assert perr.max() <= 1e-12


# --------------------------------------------------------------------------- 3. stiff drag, full runs
@pytest.fixture(scope="module")
def short_runs():
    out = {}
    for V_T in (1e-6, 1e-2, 10.0):
        d = _with(_base(), scenario__end_time=0.5,
                  model__interaction={"law": "anderson_jackson", "V_T": V_T, "m": 1.0})
        out[V_T] = _run(d)
    return out


@pytest.mark.parametrize("V_T", [1e-6, 10.0])
def test_stiff_drag_full_run(short_runs, V_T):
    """0.5 s of the 1D two-phase dam break (low-permeability scenario, V_T changed): no NaN in
    the state, each phase's volume conserved to 1e-12 (relative; end walls, nothing leaves),
    finite solid and fluid fronts at every output time."""
    scene, rec, res, choice = short_runs[V_T]
    P = res.particles
    assert choice["phases"] == 2
    assert res.t == pytest.approx(0.5)
    assert np.all(np.isfinite(P.x)) and np.all(np.isfinite(P.v)) and np.all(np.isfinite(P.H))
    for ph, name in ((0, "solid"), (1, "fluid")):
        v0 = rec.rows[0][f"{name}_volume_m3"]
        v1 = float(P.vol[P.active & (P.phase == ph)].sum())
        assert abs(v1 - v0) <= 1e-12 * v0, f"{name} volume {v0} -> {v1}"
        fr = [r[f"{name}_front_x"] for r in rec.rows]
        assert all(math.isfinite(f) for f in fr), f"{name} front not finite: {fr}"
        assert fr[-1] > fr[0]


def test_stiff_drag_needs_no_tiny_step(short_runs):
    """The stiff drag (V_T = 1e-6 m/s, relaxation time ~6e-7 s) is integrated exactly, so
    the run takes the CFL step: its number of steps is within 20 % of the V_T = 1e-2 run."""
    n_stiff = short_runs[1e-6][2].n_steps
    n_ref = short_runs[1e-2][2].n_steps
    assert abs(n_stiff - n_ref) <= 0.2 * n_ref, f"steps: V_T=1e-6 {n_stiff}, V_T=1e-2 {n_ref}"


# --------------------------------------------------------------------------- 4. limits
@pytest.fixture(scope="module")
def stiff_vs_mixture():
    """Two-phase with V_T = 1e-6 and the one-phase saturated mixture of the same release
    (10 m, solid_fraction 0.4, voellmy phi 1 deg xi 100; fluid newtonian mu 1e-3)."""
    two = _run(_with(_base(), model__interaction={"law": "anderson_jackson", "V_T": 1e-6, "m": 1.0}))
    one = _run(_with(_base(), **ONE_PHASE, material__saturated=True))
    return two, one


def test_stiff_drag_phases_move_together(stiff_vs_mixture):
    """V_T = 1e-6 m/s: the solid and fluid fronts coincide within 1 % (of the front
    distance from x = 0) at every output time."""
    (_, rec, _, _), _ = stiff_vs_mixture
    for r in rec.rows:
        s, f = r["solid_front_distance"], r["fluid_front_distance"]
        assert abs(s - f) <= 0.01 * max(s, f), f"t = {r['t']:.2f}: solid {s:.3f} m, fluid {f:.3f} m"


def test_stiff_drag_matches_one_phase_mixture(stiff_vs_mixture):
    """V_T = 1e-6 m/s: the two-phase solid runout (front at t = 2 s, from x = 0) matches the
    one-phase saturated mixture run (material.saturated = true: grain contacts carry
    rho - rho_w, like the buoyant two-phase solid) within 2 %."""
    (_, rec2, _, _), (_, rec1, _, _) = stiff_vs_mixture
    s = rec2.rows[-1]["solid_front_distance"]
    m = rec1.rows[-1]["front_distance"]
    assert abs(s - m) <= 0.02 * m, f"two-phase solid runout {s:.3f} m vs one-phase mixture {m:.3f} m " \
                                   f"({s / m - 1:+.2%})"


def test_negligible_fluid_gives_one_phase_dry():
    """phases = 2 with solid_fraction 0.999 (fluid negligible), 4 m release: the solid runout
    matches the one-phase dry run (solid_fraction 1, saturated = false, the shipped granular
    scenario's release) within 2 %."""
    rel = {"x": [0.0, 15.0], "thickness": 4.0}
    _, rec2, _, _ = _run(_with(_base(), release__box=rel, release__solid_fraction=0.999))
    _, rec1, _, _ = _run(_with(_base(), **ONE_PHASE, release__box=rel, release__solid_fraction=1.0,
                               material__saturated=False))
    s = rec2.rows[-1]["solid_front_distance"]
    m = rec1.rows[-1]["front_distance"]
    assert abs(s - m) <= 0.02 * m, f"two-phase solid {s:.3f} m vs one-phase dry {m:.3f} m"


@pytest.mark.parametrize("solid_fraction", [0.4, 0.6, 0.8])
def test_saturated_solid_carries_the_effective_weight(solid_fraction):
    """A saturated two-phase layer at rest (flat, frictional tan(phi_B) = 0.5, no excess pore
    pressure): the grain contacts of an interior solid node carry the effective weight
    (rho_s - rho_w) g h_s = (rho - rho_w) g h (Archimedes on the whole solid volume, at any
    porosity; thesis eq. 2.101), so its friction deceleration is
    f = tan(phi_B) (rho_s - rho_w) g / rho_s, within 1 %. (Below n = 0.5 a buoyancy depth of
    min(h_w, h_s) left the solid 19 % too heavy at n = 0.4, 80 % at n = 0.2.)"""
    d = _layer(1e-2, solid_fraction=solid_fraction)
    d["model"]["rheology"] = {"law": "frictional", "mu": 0.5}
    _, phys, _, P, e = _state(d)
    x = P.x[:, 0]
    mid = (P.phase == 0) & (x > 10.0) & (x < 50.0)
    expect = 0.5 * (RHO_S - RHO_W) * phys.g / RHO_S
    f = e.f[mid]
    assert np.all(np.abs(f / expect - 1.0) <= 0.01), (f.min(), f.max(), expect)


def test_liquefied_two_phase_layer_reports_p_rel_one():
    """A liquefied two-phase layer (p_rel = 1, SPH-FD on the solid nodes, flat, at rest): the
    solid's grain contacts carry nothing (friction 0 at the interior solid nodes), and the
    relative basal excess the run reports, dp_b / (rho' g h) over the mixture depth h, is 1
    within 0.02 at the first output (it is 1 / (1 - n) = 1.67 over the solid depth alone), and
    the time series' mean p_rel over the solid nodes above 0.9 (0.6 if the fluid nodes count;
    the layer's ends, 2 of 60 m, pull it a little below 1)."""
    d = _layer(1e-2, solid_fraction=0.6)
    d["release"]["p_rel"] = 1.0
    d["scenario"]["end_time"] = 0.05
    d["scenario"]["output_interval"] = 0.05
    d["model"]["pore_pressure"] = {"model": "fd", "K": 1.5e-6, "k_v": 1e6, "nz": 20}
    scene, phys, _, P, e = _state(copy.deepcopy(d))
    x = P.x[:, 0]
    mid = (P.phase == 0) & (x > 10.0) & (x < 50.0)
    assert np.all(np.abs(e.f[mid]) <= 1e-9), e.f[mid].max()
    scn = load_scenario(d)
    scene, rec, res, _ = api.simulate_scenario(scn, None)
    xs, _ = scene.terrain.cell_centres()
    inner = (xs > 10.0) & (xs < 50.0)
    p_rel = rec.last["p_rel"][0][inner]
    assert np.all(np.abs(p_rel - 1.0) <= 0.02), (p_rel.min(), p_rel.max())
    # the time series' mean over the solid nodes, not diluted by the fluid's (1 - n = 0.6)
    assert rec.rows[0]["mean_p_rel"] > 0.9, rec.rows[0]["mean_p_rel"]


@pytest.mark.parametrize("initial, mean", [("linear", 0.5), ("cosine", None)])
def test_phase_pressures_carry_the_depth_averaged_excess(initial, mean):
    """A liquefied two-phase layer (flat, 2 m, n = 0.4, p_rel = 1, SPH-FD on the solid nodes):
    the fluid's depth-integrated pressure per unit density (thesis eq. 3.164, 3.169) is
    P_w = 1/2 g h h_w + dp_mean h n / rho_w with dp_mean the depth average of the excess
    column: p_b / 2 for the linear start, the trapezoidal mean of the quarter cosine on the
    20-point grid (2/pi p_b to 0.2 %) for the cosine start; at the interior fluid nodes within
    1 %. (The basal value in its place doubles the excess term of the linear start, and over a
    drained base, p_b = -rho_w g h, makes P_w negative.)"""
    from engine.substeps import pipeline

    d = _layer(1e-2, solid_fraction=0.6, thickness=2.0)
    d["release"]["p_rel"] = 1.0
    d["model"]["pore_pressure"] = {"model": "fd", "K": 1.5e-6, "k_v": 1e6, "nz": 20,
                                   "initial_profile": initial}
    scn = load_scenario(d)
    scene = build_scene(scn, None)
    phys, num, P, _ = api.prepare(scn, scene)
    model = model_for(P, scene.terrain, scene.walls, phys, num)
    model.prepare(P, 1)
    pipeline(model, P, phys, num, scene.terrain, scene.walls)
    e = model.evaluate(P, P.x, P.v, model.stages[0])
    g, h, n = phys.g, 2.0, 0.4
    rho = 0.6 * RHO_S + 0.4 * RHO_W
    p_b = (rho - RHO_W) * g * h
    if mean is None:
        z = np.linspace(0.0, 1.0, 20)
        prof = np.cos(0.5 * np.pi * z)
        prof[-1] = 0.0
        mean = (prof.sum() - 0.5 * (prof[0] + prof[-1])) / 19
        assert abs(mean / (2 / np.pi) - 1) < 2e-3
    expect = 0.5 * g * h * n * h + mean * p_b * h * n / RHO_W
    x = P.x[:, 0]
    mid = (P.phase == 1) & (x > 10.0) & (x < 50.0)
    Pw = e.Pd[mid] * e.H[mid] ** 2
    assert np.all(np.abs(Pw / expect - 1.0) <= 0.01), (Pw.min(), Pw.max(), expect)


def _rate(vs, vw, Hw):
    """twophase.porosity_rate on a 1D lattice (spacing 0.1 m over [0, 20] m) with solid and
    fluid nodes at the same points: solid depth 0.6 m, fluid depth Hw(x), velocities vs(x),
    vw(x); returns (x, rate at the solid nodes, h_s, h)."""
    from engine import twophase
    from engine.kernels import lattice_sum
    from engine.neighbours import VerletList

    dx = 0.1
    xs = np.arange(0.0, 20.0 + 1e-9, dx)
    m = xs.size
    x = np.zeros((2 * m, 2))
    x[:m, 0] = xs
    x[m:, 0] = xs
    Hs = np.full(m, 0.6)
    H = np.concatenate((Hs, Hw(xs)))
    v = np.zeros((2 * m, 2))
    v[:m, 0] = vs(xs)
    v[m:, 0] = vw(xs)
    hsm = np.full(2 * m, 1.3 * dx)
    act = np.ones(2 * m, np.bool_)
    phase = np.concatenate((np.zeros(m, np.int8), np.ones(m, np.int8)))
    nl = VerletList(2.0, 0.2, np.zeros((0, 4)))
    nl.ensure(x, v, hsm, act)
    hmix = np.concatenate((Hs + Hw(xs), Hs + Hw(xs)))
    por = np.concatenate((Hw(xs) / (Hs + Hw(xs)), Hw(xs) / (Hs + Hw(xs))))
    w = np.zeros((2 * m, 2))
    rate = np.zeros(2 * m)
    twophase.porosity_rate(x, v, H * dx, hsm, phase, act, 2 * m, hmix, por, 0, 1,
                           1.0 / lattice_sum(0, 1, 1.3), nl.off, nl.nbr, w, rate)
    return xs, rate[:m], Hs, hmix[:m]


def test_porosity_rate_is_the_fluid_flux_through_the_skeleton():
    """The skeleton's porosity rate (third term of eq. 4.53) from conserved phase depths:
    D_s n / Dt = -(1 - n) / h d(h_w (v_w - v_s))/dx. Closed forms on a 1D lattice, interior
    nodes (3 m from the ends):
    * phases moving together with a non-uniform velocity v = 1 + 0.1 x (the mixture
      stretches, its porosity does not change): |rate| < 1e-12 1/s;
    * fluid 0.5 m/s faster than the solid over h_w = 0.4 (1 + 0.02 x): the rate is
      -(h_s / h^2) 0.5 * 0.008 within 2 %."""
    xs, r, _, _ = _rate(lambda x: 1.0 + 0.1 * x, lambda x: 1.0 + 0.1 * x, lambda x: 0.4 + 0.0 * x)
    inner = (xs > 3.0) & (xs < 17.0)
    assert np.abs(r[inner]).max() < 1e-12
    xs, r, Hs, h = _rate(lambda x: 1.0 + 0.0 * x, lambda x: 1.5 + 0.0 * x, lambda x: 0.4 * (1 + 0.02 * x))
    expect = -(Hs / h ** 2) * 0.5 * 0.4 * 0.02
    err = np.abs(r[inner] / expect[inner] - 1.0).max()
    assert err <= 0.02, err


# --------------------------------------------------------------------------- 5. auto
def _auto_choice(d):
    scn = load_scenario(d)
    return api.model_choice(scn, build_scene(scn, None))


def test_auto_chooses_one_phase_for_stiff_drag():
    """V_T = 1e-5 m/s (tau ~6e-6 s << propagation time L/sqrt(g h) ~1.5 s), no free fluid:
    auto chooses 1 phase (reason mentions the relaxation time); its runout (front at 2 s from
    x = 0; auto's mixture is saturated by default, api.prepare) matches the phases = 2 solid
    runout within 5 %, at no more than 60 % of its cost (nodes x res.n_rhs)."""
    I = {"law": "anderson_jackson", "V_T": 1e-5, "m": 1.0}
    d_auto = _with(_base(), model__phases="auto", model__interaction=I)
    _, reca, resa, ca = _run(d_auto)
    assert ca["phases"] == 1
    assert "relaxation time" in ca["phases_reason"]
    _, rec2, res2, c2 = _run(_with(_base(), model__phases=2, model__interaction=I))
    assert c2["phases"] == 2
    ra = reca.rows[-1]["front_distance"]
    r2 = rec2.rows[-1]["solid_front_distance"]
    cost_a = resa.particles.n * resa.n_rhs
    cost_2 = res2.particles.n * res2.n_rhs
    assert cost_a <= 0.6 * cost_2, f"cost auto {cost_a} vs two-phase {cost_2}"
    assert abs(ra - r2) <= 0.05 * r2, f"auto (1 phase) runout {ra:.3f} m vs two-phase {r2:.3f} m " \
                                      f"({ra / r2 - 1:+.2%})"


def test_auto_chooses_two_phases_with_free_fluid():
    """release.fluid_depth = 1 m of free water: auto chooses 2 phases (reason: free fluid)."""
    c = _auto_choice(_with(_base(), model__phases="auto", release__fluid_depth=1.0,
                           model__interaction={"law": "anderson_jackson", "V_T": 1e-5, "m": 1.0}))
    assert c["phases"] == 2 and "free fluid" in c["phases_reason"]


def test_auto_chooses_two_phases_for_weak_drag():
    """V_T = 10 m/s (tau ~0.64 s, not << 1.5 s): auto chooses 2 phases."""
    c = _auto_choice(_with(_base(), model__phases="auto",
                           model__interaction={"law": "anderson_jackson", "V_T": 10.0, "m": 1.0}))
    assert c["phases"] == 2 and "relaxation time" in c["phases_reason"]


# --------------------------------------------------------------------------- 6. bad input
BAD = {
    "porosity_zero": (dict(release__solid_fraction=1.0), "solid_fraction"),
    "V_T_zero": (dict(model__interaction={"law": "anderson_jackson", "V_T": 0.0}), "V_T"),
    "V_T_negative": (dict(model__interaction={"law": "anderson_jackson", "V_T": -1.0}), "V_T"),
    "rho_s_equal_rho_w": (dict(material__rho_s=1000.0), "rho_s"),
    "rho_s_below_rho_w": (dict(material__rho_s=900.0), "rho_s"),
    "fluid_law_one_phase": (dict(model__phases=1, model__interaction=None), "fluid_rheology"),
    "interaction_missing": (dict(model__interaction=None), "interaction"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_two_phase_input(case):
    """Each bad input raises ScenarioError whose .field contains the offending key:
    solid_fraction = 1 with phases = 2 -> 'solid_fraction'; V_T <= 0 -> 'V_T';
    rho_s <= rho_w -> 'rho_s'; a fluid law with phases = 1 -> 'fluid_rheology';
    no interaction with phases = 2 -> 'interaction'."""
    mods, key = BAD[case]
    with pytest.raises(ScenarioError) as ei:
        load_scenario(_with(_base(), **mods))
    assert ei.value.field is not None and key in ei.value.field, \
        f"field {ei.value.field!r} does not name {key!r} (message: {ei.value.message})"


def test_pore_pressure_conductivity_defaults_to_the_drag_law():
    """``pore_pressure.K`` left out: c_v = K E_m / (rho_w g) (eq. 3.196) with the K the drag law
    implies, Anderson-Jackson's ``equivalent_K(n, V_T, m)`` (eq. 3.174) at the release porosity;
    without a drag law and without K, c_v = 0 (no consolidation)."""
    from engine.config import c_v_of
    from engine.interaction import equivalent_K

    raw = _layer(0.01)
    raw["model"]["pore_pressure"] = {"model": "cosine", "k_v": 1.0e6}
    scn = load_scenario(raw)
    n = 1.0 - scn.release.solid_fraction
    K = equivalent_K(n, scn.model.interaction.V_T, scn.model.interaction.m, RHO_S, RHO_W)
    assert api.drag_conductivity(scn) == pytest.approx(K, rel=1e-12)
    phys, _, _, _ = api.prepare(scn, api.build_scene(scn, None))
    alpha = 1.0  # nu = 0.5
    assert phys.c_v == pytest.approx(K * 1.0e6 / alpha / (RHO_W * 9.81), rel=1e-12) and phys.c_v > 0
    assert c_v_of(scn, None) == 0.0
