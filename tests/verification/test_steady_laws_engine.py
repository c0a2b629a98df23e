"""Steady uniform flow of every basal law with a steady speed on an infinite slope, by a full
engine run (docs/model.md section 4; thesis chapter 2).

A 1D long block (normal depth h, solid fraction 1 so rho = rho_s, no pore pressure, no
curvature) on a plane of slope theta, from rest. In the middle of the block, away from the
ends' rarefactions, the depth stays uniform and the bed speed tends to the u at which
tau_B(h, u) = rho g h sin(theta):

* newtonian (eq. 2.55)   u = rho g h^2 sin / (3 mu)                       rho 2000, h 0.1, 10 deg, mu 50   -> 0.2271 m/s
* bingham exact (2.68)   u = tau_B h/(6 mu) (1-eta)^2 (2+eta), eta = tau_y/tau_B, tau_B = rho g h sin
                                                                          rho 2000, h 1, 10 deg, mu 100, tau_y 1000 -> 6.500 m/s
* voellmy (2.99)         u = sqrt(xi h (sin - mu cos))                    rho 2650, h 1, 30 deg, mu 0.2, xi 500 -> 12.78 m/s
* bagnold (2.61)         u = 2/5 h^1.5 sqrt(rho g sin / (mu_B sin phi_B)) rho 2000, h 1, 10 deg, mu_B 40, phi_B 30 -> 5.221 m/s

Each run must reach the law's steady speed within 1 % (mean bed speed of the middle 20 % of
the nodes at the end time). End times are >= 7 relaxation times: newtonian k = 3 mu/(rho h^2) =
7.5/s (end 2 s); voellmy and bagnold relax as tanh with time scale u_eq / (g sin(theta)(1 - ..)),
4.0 s and 3.1 s (ends 24 s, 20 s); bingham near steady state linearly at
k = (dtau_B/du)/(rho h) = 0.154/s, from rest about 30 s to come within 1 % (end 60 s). Block
lengths exceed 2 sqrt(g h) t_end so the ends' rarefactions do not reach the middle, which is
checked (depth uniform within 1 %). The speed is also checked against the steady speed at the
engine's own middle depth (within 0.3 %: the law and the friction projection are then exact
to the lattice error of the kernel sum).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.api import simulate_scenario
from engine.config import load_scenario
from engine.outputs import CollectingSink
from engine.rheology import LAWS

G = 9.81


def u_newtonian(h, th, rho=2000.0, mu=50.0):
    return rho * G * h * h * math.sin(th) / (3 * mu)


def u_bingham(h, th, rho=2000.0, mu=100.0, tau_y=1000.0):
    tau = rho * G * h * math.sin(th)
    eta = tau_y / tau
    return tau * h / (6 * mu) * (1 - eta) ** 2 * (2 + eta)


def u_voellmy(h, th, mu=0.2, xi=500.0):
    return math.sqrt(xi * h * (math.sin(th) - mu * math.cos(th)))


def u_bagnold(h, th, rho=2000.0, mu_B=40.0, phi_deg=30.0):
    return 0.4 * h ** 1.5 * math.sqrt(rho * G * math.sin(th) / (mu_B * math.sin(math.radians(phi_deg))))


# law: (rheology, rho_s, slope, h, block length, plane length, cell, end time, output interval, u(h, theta))
CASES = {
    "newtonian": ({"law": "newtonian", "mu": 50.0}, 2000.0, 10.0, 0.1, 20.0, 40.0, 0.1, 2.0, 0.25, u_newtonian),
    "bingham": ({"law": "bingham", "mu": 100.0, "tau_y": 1000.0, "exact": True}, 2000.0, 10.0, 1.0,
                1000.0, 1500.0, 1.0, 60.0, 5.0, u_bingham),
    "voellmy": ({"law": "voellmy", "mu": 0.2, "xi": 500.0}, 2650.0, 30.0, 1.0, 300.0, 700.0, 1.0, 24.0, 2.0, u_voellmy),
    "bagnold": ({"law": "bagnold", "mu_B": 40.0, "phi_deg": 30.0}, 2000.0, 10.0, 1.0, 200.0, 400.0, 1.0, 20.0, 2.0,
                u_bagnold),
}


def test_cases_cover_the_laws_with_a_steady_speed():
    """Every case names a law of engine.rheology.LAWS, and the closed forms give the quoted
    speeds (0.2271, 6.500, 12.78, 5.221 m/s to 0.05 %)."""
    assert set(CASES) <= set(LAWS)
    for law, u in (("newtonian", 0.2271), ("bingham", 6.500), ("voellmy", 12.78), ("bagnold", 5.221)):
        c = CASES[law]
        assert abs(c[-1](c[3], math.radians(c[2])) - u) / u < 5e-4


@pytest.mark.parametrize("law", list(CASES))
def test_engine_reaches_steady_speed(law):
    """Full engine run from rest: the mean bed speed of the middle 20 % of the block at the end
    is the law's steady speed at the nominal depth within 1 %; the middle depth is uniform
    within 1 % at every output; and the speed equals the closed form at the engine's own middle
    depth within 0.3 %."""
    rheo, rho_s, slope, h, L, plane, cell, end, out, ufun = CASES[law]
    scn = load_scenario({
        "scenario": {"name": f"steady_{law}", "end_time": end, "output_interval": out, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": slope, "length": plane, "cell": cell},
        "release": {"box": {"x": [10.0, 10.0 + L], "thickness": h}, "solid_fraction": 1.0},
        "material": {"rho_s": rho_s},
        "model": {"rheology": rheo, "pore_pressure": {"model": "none"}, "curvature": False},
        "numerics": {"stop_ke_fraction": 0.0},
    })
    sink = CollectingSink(grids=False)
    simulate_scenario(scn, sink=sink)
    th = math.radians(slope)
    for p in sink.profiles:
        o = np.argsort(p["x"])
        m = o[int(0.4 * o.size):int(0.6 * o.size)]
        assert np.all(np.abs(p["hn"][m] - h) < 0.01 * h), (law, p["t"], p["hn"][m].min(), p["hn"][m].max())
    assert abs(p["t"] - end) < 1e-6
    u = float(p["speed"][m].mean())
    ue = ufun(h, th)
    assert abs(u - ue) / ue < 0.01, f"{law}: u = {u:.5f} m/s vs steady {ue:.5f} m/s ({(u - ue) / ue:+.3%})"
    h_eng = float(p["hn"][m].mean())
    ue2 = ufun(h_eng, th)
    assert abs(u - ue2) / ue2 < 0.003, f"{law}: u = {u:.5f} vs steady at h = {h_eng:.5f}: {ue2:.5f}"
