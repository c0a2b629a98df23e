"""The porosity term of eq. 4.53 under the drag: the skeleton's porosity moves by the fluid's
flux through it over the step, and the drag relaxes the relative velocity within the step.

* Closed form (uniform fields, ``interaction.relax_pair``): the relative velocity decays as
  ``w0 exp(-t/tau)``, so its mean over a step dt is ``w0 (1 - exp(-dt/tau)) tau/dt``;
  ``twophase.step_mean_factor`` must equal ``(1 - exp(-z))/z`` with ``z = dt/tau``, tau from
  ``engine.select``'s relaxation time, to 1e-12 relative, and 1 at fluid nodes and without a
  drag law.
* A stiff drag (Darcy K = 1.5e-6 m/s, the Trondheim flume's; tau ~ 1e-7 s) with a stiff
  skeleton (k_v = 1e6 Pa, E_m / (rho' g h) ~ 1e3): with the term on, a two-phase SPH-FD
  release stays finite and its mean relative pore pressure stays within 0.05 of the run
  without the term (the phases lock, the porosity cannot change by more than seepage). Before
  the step-mean factor this run blew up (time steps of 5e-5 s, excess pressures of 1e5 Pa)."""

from __future__ import annotations

import math

import numpy as np

from engine import twophase
from engine.config import load_scenario
from engine.interaction import drag_coeff
from engine.law_params import DRAG


def test_step_mean_factor_is_the_exact_decay_mean():
    rho_s, rho_w, g = 2650.0, 1000.0, 9.81
    checked = 0
    for K in (1e-1, 1e-3, 1.5e-6):
        params = DRAG.pack(DRAG["darcy"].params(K=K), rho_s, rho_w, g)
        law = DRAG["darcy"].law_id
        por = np.array([0.2, 0.4, 0.6, 0.4])
        phase = np.array([0, 0, 0, 1], np.int8)
        out = np.zeros(4)
        for dt in (1e-4, 1e-2):
            twophase.step_mean_factor(por, phase, np.ones(4, np.bool_), law, params, rho_s, rho_w, dt, out)
            for i in range(3):
                n = por[i]
                lam = drag_coeff(law, n, params) * (1 / ((1 - n) * rho_s) + 1 / (n * rho_w))
                z = lam * dt
                assert math.isclose(out[i], -math.expm1(-z) / z, rel_tol=1e-12)
                checked += 1
            assert out[3] == 1.0
    assert checked == 18
    twophase.step_mean_factor(por, phase, np.ones(4, np.bool_), -1, params, rho_s, rho_w, 1e-2, out)
    assert np.all(out == 1.0)
    # the two limits: a loose drag keeps the rate, a stiff one leaves tau / dt of it
    twophase.step_mean_factor(por, phase, np.ones(4, np.bool_), law, params, rho_s, rho_w, 1e-2, out)
    assert out[1] < 1e-4


def _release(porosity_source: bool):
    return load_scenario({
        "scenario": {"end_time": 0.4, "output_interval": 0.1, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 15.0, "length": 6.0, "cell": 0.02, "end_walls": True},
        "release": {"box": {"x": [0.5, 1.5], "thickness": 0.1}, "solid_fraction": 0.6, "p_rel": 1.0},
        "material": {"rho_s": 2650.0, "rho_w": 1000.0},
        "model": {"phases": 2, "rheology": {"law": "frictional", "phi_deg": 35.0},
                  "fluid_rheology": {"law": "manning", "n": 0.025},
                  "interaction": {"law": "darcy", "K": 1.5e-6},
                  "pore_pressure": {"model": "fd", "K": 1.5e-6, "k_v": 1.0e6, "nz": 12,
                                    "initial_profile": "cosine", "porosity_source": porosity_source}},
        "numerics": {"spacing": 0.025, "stop_ke_fraction": 0.0},
    })


def test_stiff_drag_with_the_porosity_term_stays_finite():
    from engine import api

    res = {}
    for ps in (True, False):
        _, rec, run, _ = api.simulate_scenario(_release(ps))
        rows = rec.rows
        assert len(rows) >= 4
        assert all(np.isfinite(r["mean_p_rel"]) and np.isfinite(r["max_basal_excess_pa"]) for r in rows)
        res[ps] = (run.n_steps, [r["mean_p_rel"] for r in rows], rec.rows[-1]["max_basal_excess_pa"])
    steps_on, prel_on, pb_on = res[True]
    steps_off, prel_off, pb_off = res[False]
    assert max(abs(a - b) for a, b in zip(prel_on, prel_off)) < 0.05, (prel_on, prel_off)
    # the overburden bounds the excess: rho' g h with h = 0.1 m is about 1 kPa
    assert pb_on < 3.0 * max(pb_off, 1.0), (pb_on, pb_off)
    assert steps_on < 1.5 * steps_off, (steps_on, steps_off)
