"""A locked two-phase front stays one front in 2D (engine/substeps.py ``Drag``,
engine/twophase.py ``drag_exchange``, ``velocity_gradient``).

Reference: the drag of thesis eq. 3.174, ``C h (v_w - v_s)``, with the Anderson-Jackson
coefficient of a low permeability (V_T = 1e-4 m/s: tau = 1 / lambda of order 1e-5 s, far below
the step) locks the phases: their relative velocity relaxes to the drift ``a tau`` of the forces'
relative acceleration ``a`` (``drag_exchange``'s closed form), ~1e-4 m/s here, so the mixture
moves as one (thesis 3.5: the phases separate only at a high permeability). Over 8 s the fluid
front cannot get ahead of the solid's by more than ~1e-3 m from the drift; asserted: within two
node spacings (1.0 m; the discretization of a front), and no fluid node faster than the fastest
solid node by more than 0.5 m/s.

Set-up: a saturated block (8 x 6 x 1 m, porosity 0.28, liquefied p_rel = 1, quarter-cosine pore
pressure as Yu Tung-like's, K = 6.6e-6 m/s, k_v = 8e7 Pa; Perzyna solid phi = 40 deg,
mu_PZ = 1e-4 s; Newtonian fluid, the viscosity of water) released on a 25 deg plane 60 m x 12 m
with side walls, 0.5 m spacing (384 nodes), run to 8 s. Fronts: the largest downslope x of
each phase's active nodes, at every 0.25 s output.

Measured (one thread): the uncorrected drag (G = 0) 0.50 m / 0.04 m/s; each node's own-phase
gradient (with both guards) 15.4 m / 12.2 m/s: a fluid node at the front's lateral corner
loses its solid partners from ~3 s and runs free; the mixture's gradient 13.5 m / 10.6 m/s;
the solid phase's field at both nodes 11.2 m / 9.7 m/s; with ``velocity_gradient``'s edge guard
(G = 0 where the own-phase neighbours are one-sided) 0.50 m / 0.07 m/s; both, as
``substeps.Drag`` runs them in 2D, 0.46 m / 0.07 m/s.
"""

from __future__ import annotations

import numpy as np

from engine import api
from engine.config import load_scenario
from engine.scene import build_scene
from engine.solver import simulate

SPACING = 0.5
END = 8.0


def _fronts():
    scn = load_scenario({
        "scenario": {"name": "locked-front-2d", "end_time": END, "dimension": 2, "output_interval": 0.25},
        "terrain": {"kind": "plane", "slope_deg": 25.0, "length": 60.0, "width": 12.0, "cell": SPACING,
                    "end_walls": False, "side_walls": True},
        "release": {"box": {"x": [1.0, 9.0], "y": [-3.0, 3.0], "thickness": 1.0}, "solid_fraction": 0.72,
                    "p_rel": 1.0},
        "material": {"rho_s": 2650.0, "rho_w": 1000.0},
        "model": {"phases": 2,
                  "rheology": {"law": "perzyna_variant", "phi_deg": 40.0, "mu_PZ": 1.0e-4, "N": 1.0, "n1": 1.0},
                  "fluid_rheology": {"law": "newtonian", "mu": 1e-3},
                  "interaction": {"law": "anderson_jackson", "V_T": 1e-4, "m": 1.0},
                  "pore_pressure": {"model": "cosine", "K": 6.6e-6, "k_v": 8.0e7}},
        "numerics": {"spacing": SPACING, "smoothing": "constant", "integrator": "rk4", "stop_ke_fraction": 0.0},
    })
    scene = build_scene(scn, None)
    phys, num, P, choice = api.prepare(scn, scene)
    assert choice["phases"] == 2 and num.dim == 2
    rows = []

    def on(s):
        a, ph, x = s["active"], s["phase"], s["x"]
        sp = np.linalg.norm(s["v"], axis=1)
        sol, flu = a & (ph == 0), a & (ph == 1)
        rows.append((s["t"], x[flu, 0].max() - x[sol, 0].max(), sp[flu].max() - sp[sol].max(), int(flu.sum())))

    simulate(P, scene.terrain, scene.walls, phys, num, END, 0.25, on_output=on)
    return rows, int((P.phase == 1).sum())


def test_locked_fluid_front_stays_with_the_solid_front():
    rows, n_fluid = _fronts()
    assert rows[-1][0] >= END - 1e-9 and len(rows) >= 30
    ahead = max(r[1] for r in rows)
    faster = max(r[2] for r in rows)
    assert ahead <= 2.0 * SPACING, f"the fluid front got {ahead:.2f} m ahead of the solid front"
    assert faster <= 0.5, f"a fluid node ran {faster:.2f} m/s faster than the fastest solid node"
    assert min(r[3] for r in rows) == n_fluid, "a fluid node left the domain (ran off the 60 m plane)"
