"""The SPH-FD columns start from the state the scene describes (issue 10; eq. 4.53; thesis
Figure 5-12a).

A static layer 3 m thick on flat ground between end walls (it cannot flow), impermeable base,
drained top, p_rel = 1, c_v = 0.02 m2/s, T_v = c_v t / h^2:

* ``initial_profile = "linear"``: the excess is ``rho' g (h - z)`` through the
  depth, so the first output's relative pore pressure is 1 at every FD point below the surface;
  the basal excess then follows Terzaghi's series for that start,
  ``p_b / p_b0 = sum_m 2 / M^2 exp(-M^2 T_v)``, ``M = (2m + 1) pi / 2``, within 0.02 for
  T_v <= 1;
* ``"cosine"``: the basal excess decays as ``exp(-pi^2 T_v / 4)`` within 0.02;
* ``"uniform"``: ``p_b / p_b0 = sum_m 2 / M sin(M) exp(-M^2 T_v)`` within 0.02 (checked where
  the FD grid resolves the start's jump at the surface, T_v >= 0.05).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario

H, CV = 3.0, 0.02
T_END = H * H / CV  # T_v = 1


def _run(initial):
    scn = load_scenario({
        "scenario": {"end_time": T_END, "output_interval": T_END / 20, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 0.0, "length": 30.0, "cell": 0.5, "end_walls": True},
        "release": {"box": {"x": [0.0, 30.0], "thickness": H}, "solid_fraction": 0.6, "p_rel": 1.0},
        "material": {"rho_s": 2750.0, "rho_w": 1000.0},
        "model": {"phases": 1, "rheology": {"law": "frictional", "phi_deg": 30.0},
                  "pore_pressure": {"model": "fd", "c_v": CV, "k_v": 1e6, "nz": 41,
                                    "initial_profile": initial}},
        "numerics": {"spacing": 1.0, "stop_ke_fraction": 0.0, "time_step": "lagrangian"},
    })
    frames = []

    def grab(s):
        frames.append((s["t"], s["pb"].copy(), s["hn"].copy(), s["p_column"].copy()))

    scene = api.build_scene(scn, None)
    phys, num, P, _ = api.prepare(scn, scene)
    api.simulate(P, scene.terrain, scene.walls, phys, num, T_END, T_END / 20, on_output=grab)
    return frames, phys


def _series(Tv, weight, terms=400):
    return sum(weight(M) * math.exp(-M * M * Tv) for M in ((2 * m + 1) * math.pi / 2 for m in range(terms)))


def test_the_default_start_is_linear():
    assert load_scenario({"scenario": {"end_time": 1.0}, "terrain": {"kind": "plane"},
                          "release": {"box": {"x": [1.0, 5.0]}}}).model.pore_pressure.initial_profile == "linear"


def test_linear_start_is_liquefied_through_the_depth_and_follows_its_series():
    frames, phys = _run("linear")
    t0, pb0, h0, col0 = frames[0]
    mid = slice(8, 22)  # interior nodes, away from the walls
    zeta = np.linspace(0.0, 1.0, col0.shape[1])
    over = phys.rho_b * phys.g * h0[mid, None] * (1.0 - zeta[None, :-1])  # rho' g (h - z)
    assert np.allclose(col0[mid, :-1] / over, 1.0, atol=1e-9)
    p_b0 = pb0[mid].mean()
    worst = 0.0
    for t, pb, h, _ in frames[1:]:
        Tv = CV * t / h[mid].mean() ** 2
        want = _series(Tv, lambda M: 2.0 / (M * M))
        worst = max(worst, abs(pb[mid].mean() / p_b0 - want))
    assert worst <= 0.02, worst
    assert frames[-1][0] == pytest.approx(T_END)


def test_cosine_start_decays_as_its_first_mode():
    frames, _ = _run("cosine")
    mid = slice(8, 22)
    p_b0 = frames[0][1][mid].mean()
    for t, pb, h, _ in frames[1:]:
        Tv = CV * t / h[mid].mean() ** 2
        assert abs(pb[mid].mean() / p_b0 - math.exp(-math.pi ** 2 * Tv / 4)) <= 0.02, t


def test_uniform_start_follows_its_series():
    frames, _ = _run("uniform")
    mid = slice(8, 22)
    p_b0 = frames[0][1][mid].mean()
    checked = 0
    for t, pb, h, _ in frames[1:]:
        Tv = CV * t / h[mid].mean() ** 2
        if Tv < 0.05:
            continue
        want = _series(Tv, lambda M: 2.0 * math.sin(M) / M)
        assert abs(pb[mid].mean() / p_b0 - want) <= 0.02, (t, pb[mid].mean() / p_b0, want)
        checked += 1
    assert checked >= 10
