"""A saturated two-phase layer sliding on flat ground: the drag, the buoyancy and the solid's
Coulomb friction against their closed form (thesis eq. 3.168, 3.174, 2.99/2.101).

Uniform layer, h = 2 m, porosity n = 0.6, rho_s = 2500, rho_w = 1000 kg/m3, frictional solid
(tan(phi_B) = 0.5, or 1 deg as the dam break's), Newtonian water (mu = 1e-3 Pa s, its friction ~1e-6 of the solid's), both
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

The two cases at phi_B = 1 deg start the solid at rest under water moving at 1 m/s: the drag
on it, C h w = 15.7 kPa at V_T = 0.75 m/s, is 76 times the Coulomb strength
(rho_s - rho_w) g h_s tan(1 deg) = 205 Pa, so the solid cannot stay at rest: it is at rest
under moving water only while w <= V_T n^(m-1) tan(phi_B) = 1.3 cm/s (eq. 3.174). This is why
the dam break's high-permeability solid cannot stop while the water runs over it (thesis
5.2); it can stop only where the water has left it.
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
N_POR, H, T = 0.6, 2.0, 0.3
TAN_1 = math.tan(math.radians(1.0))
# (V_T, tan(phi_B), (v_s0, v_w0))
CASES = [(0.01, 0.5, (5.0, 5.0)), (0.01, 0.5, (4.0, 6.0)), (0.75, 0.5, (5.0, 5.0)), (0.75, 0.5, (4.0, 6.0)),
         (100.0, 0.5, (5.0, 5.0)), (100.0, 0.5, (4.0, 6.0)),
         # the dam break's solid (phi_B = 1 deg) at rest under water moving at 1 m/s
         (0.75, TAN_1, (0.0, 1.0)), (0.01, TAN_1, (0.0, 1.0))]


def _layer(V_T: float, tan_phi: float, length: float = 60.0, spacing: float = 0.5) -> dict:
    return {
        "scenario": {"name": "sliding-layer", "end_time": T, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 0.0, "length": length, "cell": spacing, "end_walls": True},
        "release": {"box": {"x": [0.0, length], "thickness": H}, "solid_fraction": 1.0 - N_POR},
        "material": {"rho_s": RHO_S, "rho_w": RHO_W},
        "model": {"phases": 2, "rheology": {"law": "frictional", "mu": tan_phi},
                  "fluid_rheology": {"law": "newtonian", "mu": 1e-3},
                  "interaction": {"law": "anderson_jackson", "V_T": V_T, "m": 1.0},
                  "pore_pressure": {"model": "none"}},
        "numerics": {"spacing": spacing, "smoothing": "constant", "integrator": "rk4", "stop_ke_fraction": 0.0},
    }


def _closed_form(V_T: float, tan_phi: float, v_s0: float, v_w0: float, t: float):
    ms, mw = (1.0 - N_POR) * RHO_S * H, N_POR * RHO_W * H
    M = ms + mw
    C = N_POR * (1.0 - N_POR) / (V_T * N_POR) * (RHO_S - RHO_W) * G
    tau = 1.0 / (C * (1.0 / ((1.0 - N_POR) * RHO_S) + 1.0 / (N_POR * RHO_W)))
    F = (RHO_S - RHO_W) * G * (1.0 - N_POR) * H * tan_phi
    vbar = (ms * v_s0 + mw * v_w0 - F * t) / M
    w_inf = F * tau / ms
    w = w_inf + (v_w0 - v_s0 - w_inf) * math.exp(-t / tau)
    return vbar - mw / M * w, vbar + ms / M * w


@pytest.mark.parametrize("V_T, tan_phi, v0", CASES)
def test_sliding_layer_matches_closed_form(V_T, tan_phi, v0):
    scn = load_scenario(_layer(V_T, tan_phi))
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
    es, ew = _closed_form(V_T, tan_phi, v0[0], v0[1], T)
    assert np.all(np.abs(vs - es) <= 5e-3), (vs.min(), vs.max(), es)
    assert np.all(np.abs(vw - ew) <= 5e-3), (vw.min(), vw.max(), ew)
    w, ew_rel = vw.mean() - vs.mean(), ew - es
    assert abs(w - ew_rel) <= 0.03 * abs(ew_rel), f"relative velocity {w:.5f} vs closed form {ew_rel:.5f} m/s"


# --------------------------------------------------------------------------- Ritter, two phases
H0, X0, T_END = 1.0, 10.0, 1.0  # tests/verification/test_ritter.py's set-up
C0 = math.sqrt(G * H0)


def ritter_depth(x: np.ndarray, t: float) -> np.ndarray:
    """Ritter's depth h(x, t) of the dry-bed dam break (as in test_ritter.py)."""
    xi = (x - X0) / t
    h = np.where(xi <= -C0, H0, (2 * C0 - xi) ** 2 / (9 * G))
    return np.where(xi >= 2 * C0, 0.0, h)

def _ritter_two_phase(V_T: float):
    scn = load_scenario({
        "scenario": {"name": "ritter-two-phase", "end_time": T_END, "output_interval": T_END, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 0.0, "length": 30.0, "cell": 0.01, "end_walls": True},
        "release": {"box": {"x": [0.0, X0], "thickness": H0}, "solid_fraction": 1.0 - N_POR},
        "material": {"rho_s": RHO_S, "rho_w": RHO_W},
        "model": {"phases": 2, "rheology": {"law": "frictional", "mu": 1e-9},
                  "fluid_rheology": {"law": "newtonian", "mu": 1e-9},
                  "interaction": {"law": "anderson_jackson", "V_T": V_T, "m": 1.0},
                  "pore_pressure": {"model": "none"}, "curvature": False},
        "numerics": {"stop_ke_fraction": 0.0},
        "report": {"runout_origin": [X0, 0.0]},
    })
    return api.simulate_scenario(scn)


@pytest.mark.parametrize("V_T", [0.01, 100.0])
def test_two_phase_ritter(V_T):
    """Ritter's dry-bed dam break (h0 = 1 m behind a dam at x0 = 10 m, frictionless, 1 s; the
    set-up of tests/verification/test_ritter.py) as a saturated two-phase release, porosity 0.6.
    With a uniform porosity the phase pressures of eq. 3.169 give both phases the mixture's
    acceleration -g grad(h) (the interface term vanishes with grad n), so whatever the drag the
    phases move together and the mixture depth is Ritter's h(x, t): the front where it equals
    h_f lies at x0 + (2 sqrt(g h0) - 3 sqrt(g h_f)) t. Asserted at the default fidelity, for a
    locked drag (V_T = 0.01 m/s, tau = 0.6 ms) and a loose one (V_T = 100 m/s, tau = 6.4 s):
    the mixture front at h_f = 0.01 m and the solid front (solid depth 0.01 m, mixture
    h_f = 0.025 m) within 3 % of the distance travelled past the dam, and the L1 error of the
    mixture depth over the wave below 5 % (the one-phase test's bounds). Before the pairs' local
    relative velocity (``twophase.drag_exchange``), the locked drag averaged each phase's
    velocity over the kernel at every step and held the front 30 % short (3.74 m, not 5.32 m)."""
    scene, rec, res, _ = _ritter_two_phase(V_T)
    last = rec.rows[-1]
    assert abs(last["t"] - T_END) < 1e-9
    for key, h_f in (("front_distance", 0.01), ("solid_front_distance", 0.01 / (1.0 - N_POR))):
        exp = (2.0 * C0 - 3.0 * math.sqrt(G * h_f)) * T_END
        got = last[key]
        assert abs(got - exp) <= 0.03 * exp, f"V_T = {V_T}: {key} {got:.3f} m vs Ritter {exp:.3f} m"
    xs = scene.terrain.cell_centres()[0]
    h = rec.last["solid_depth"][0] + rec.last["fluid_depth"][0]
    w = xs >= X0 - C0 * T_END
    he = ritter_depth(xs[w], T_END)
    l1 = float(np.abs(h[w] - he).sum() / np.abs(he).sum())
    assert l1 < 0.05, f"V_T = {V_T}: L1 error of the mixture depth {l1:.3%}"
