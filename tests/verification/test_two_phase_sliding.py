"""A saturated two-phase layer sliding on flat ground: the drag, the buoyancy and the solid's
Coulomb friction against their closed form (thesis eq. 3.168, 3.174, 2.99/2.101).

Uniform layer, h = 2 m, porosity n = 0.6, rho_s = 2500, rho_w = 1000 kg/m3, frictional solid
tan(phi_B) = 0.5, Newtonian water (mu = 1e-3 Pa s, its friction ~1e-6 of the solid's), both
phases started at (v_s0, v_w0). Per unit area the masses are m_s = (1-n) rho_s h and
m_w = n rho_w h (M their sum); the grain contacts carry the effective (buoyant) weight, so the
solid's friction is the constant F = (rho_s - rho_w) g (1-n) h tan(phi_B) while it slides; the
drag of eq. 3.174 is C h (v_w - v_s) with C = n (1-n) (rho_s - rho_w) g / (V_T n^m). Then

    M vbar(t) = M vbar0 - F t                                     (mixture momentum)
    w(t) = w_inf + (w0 - w_inf) exp(-t / tau),   w_inf = F tau / m_s  (relative velocity)
    1/tau = C (1/((1-n) rho_s) + 1/(n rho_w)),   v_s = vbar - m_w w / M,  v_w = vbar + m_s w / M

At 0.3 s the interior nodes' velocities must match within 5e-3 m/s (0.1 % of v0) and the
relative velocity v_w - v_s within 3 % of the closed form's (V_T = 0.01 m/s, tau = 0.6 ms: the
drift w_inf = 1.9 mm/s of a locked mixture; V_T = 0.75 m/s, the thesis's high permeability,
tau = 48 ms: 0.14 m/s; V_T = 100 m/s, tau = 6.4 s: the phases nearly free). The steady drift
is what lets the water leave a skeleton held back by its friction (the dam break's high
permeability, thesis 5.2); the drag step applied after the step's other forces left it 16 %
short at V_T = 0.75 (dt / tau = 0.26) and zero at V_T = 0.01 (dt >> tau).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario
from engine.scene import build_scene
from engine.solver import simulate

RHO_S, RHO_W, G = 2500.0, 1000.0, 9.81
N_POR, H, TAN_PHI, T = 0.6, 2.0, 0.5, 0.3


def _layer(V_T: float, length: float = 60.0, spacing: float = 0.5) -> dict:
    return {
        "scenario": {"name": "sliding-layer", "end_time": T, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 0.0, "length": length, "cell": spacing, "end_walls": True},
        "release": {"box": {"x": [0.0, length], "thickness": H}, "solid_fraction": 1.0 - N_POR},
        "material": {"rho_s": RHO_S, "rho_w": RHO_W},
        "model": {"phases": 2, "rheology": {"law": "frictional", "mu": TAN_PHI},
                  "fluid_rheology": {"law": "newtonian", "mu": 1e-3},
                  "interaction": {"law": "anderson_jackson", "V_T": V_T, "m": 1.0},
                  "pore_pressure": {"model": "none"}},
        "numerics": {"spacing": spacing, "smoothing": "constant", "integrator": "rk4", "stop_ke_fraction": 0.0},
    }


def _closed_form(V_T: float, v_s0: float, v_w0: float, t: float):
    ms, mw = (1.0 - N_POR) * RHO_S * H, N_POR * RHO_W * H
    M = ms + mw
    C = N_POR * (1.0 - N_POR) / (V_T * N_POR) * (RHO_S - RHO_W) * G
    tau = 1.0 / (C * (1.0 / ((1.0 - N_POR) * RHO_S) + 1.0 / (N_POR * RHO_W)))
    F = (RHO_S - RHO_W) * G * (1.0 - N_POR) * H * TAN_PHI
    vbar = (ms * v_s0 + mw * v_w0 - F * t) / M
    w_inf = F * tau / ms
    w = w_inf + (v_w0 - v_s0 - w_inf) * math.exp(-t / tau)
    return vbar - mw / M * w, vbar + ms / M * w


@pytest.mark.parametrize("V_T", [0.01, 0.75, 100.0])
@pytest.mark.parametrize("v0", [(5.0, 5.0), (4.0, 6.0)])
def test_sliding_layer_matches_closed_form(V_T, v0):
    scn = load_scenario(_layer(V_T))
    scene = build_scene(scn, None)
    phys, num, P, choice = api.prepare(scn, scene)
    assert choice["phases"] == 2
    P.v[P.phase == 0, 0] = v0[0]
    P.v[P.phase == 1, 0] = v0[1]
    x0 = P.x[:, 0].copy()
    res = simulate(P, scene.terrain, scene.walls, phys, num, T, T)
    assert res.t == pytest.approx(T, abs=1e-9)
    mid = (x0 > 24.0) & (x0 < 36.0)  # the end walls' waves (sqrt(g h) = 4.4 m/s) reach ~2 m in
    vs = P.v[mid & (P.phase == 0), 0]
    vw = P.v[mid & (P.phase == 1), 0]
    es, ew = _closed_form(V_T, v0[0], v0[1], T)
    assert np.all(np.abs(vs - es) <= 5e-3), (vs.min(), vs.max(), es)
    assert np.all(np.abs(vw - ew) <= 5e-3), (vw.min(), vw.max(), ew)
    w, ew_rel = vw.mean() - vs.mean(), ew - es
    assert abs(w - ew_rel) <= 0.03 * abs(ew_rel), f"relative velocity {w:.5f} vs closed form {ew_rel:.5f} m/s"
