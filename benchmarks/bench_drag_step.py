"""The interaction drag's step against its closed form at three time steps (issue 18 item 2:
the defect that keeps Yu Tung-like from converging in dt; a benchmark, not a test).

    python benchmarks/bench_drag_step.py [--out benchmarks/results/drag_step.json]

Closed form: the drag of eq. 3.174 is ``C h (v_w - v_s)``, a force on the relative velocity of
the two phases at the same point (thesis eq. 3.170-3.176). Both phases carrying the same
velocity field ``u(x)`` have no relative velocity anywhere, so the drag is zero and ``u`` is
unchanged over any time ``T``: the exact result of the drag sub-step (``engine.substeps.Drag``)
applied ``T / dt`` times is the field it started from. Set-up: a saturated 1D layer (h = 2 m,
porosity 0.6, 0.5 m spacing, the locked drag of V_T = 0.01 m/s, tau = 0.6 ms << dt) carrying
``u(x) = U sin(2 pi x / 12 m)`` (U = 1 m/s) in both phases; the drag step alone, positions
fixed, T = 0.2 s with dt = 0.02, 0.01 and 0.005 s (10, 20, 40 steps). Measured over the
interior nodes (5 m from the walls): the largest change of a node's velocity, over U. The same
in 2D (``dimension = 2`` rows): a 40 m x 16 m layer with side walls, 0.5 m lattice, the same
``u(x)`` along x; the change's length ``|v - (u, 0)|`` over U.

A consistent step gives a change that does not grow as dt shrinks. The pairwise exchange of
``twophase.drag_exchange`` relaxes ``v_j - v_i`` of a solid and a fluid node a kernel length
apart: in the stiff limit it moves each node part of the way to the other phase's kernel mean
at every step, whatever dt, a velocity diffusion ~ h^2 / dt (an increment per step that is not
proportional to dt), so the loss doubles each time dt halves: 8.8 / 16.6 / 30.2 % of U in 1D,
8.3 / 15.7 / 28.7 % in 2D (over 10 / 20 / 40 steps). The pairs' local relative velocity
``v_j - v_i - Gbar (x_j - x_i)`` (now in 1D and 2D) leaves 0.26 / 0.51 / 1.01 % in 1D and
0.23 / 0.45 / 0.90 % in 2D: still per step (the field's cubic part), 34 times less.
docs/accuracy-vs-cost.md gives the figures and what they do to the Yu Tung-like runout.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from engine import api  # noqa: E402 - after the sys.path insert
from engine.config import load_scenario  # noqa: E402
from engine.rhs import model_for  # noqa: E402
from engine.scene import build_scene  # noqa: E402
from engine.substeps import Drag, Increment  # noqa: E402

RHO_S, RHO_W, N_POR, H = 2500.0, 1000.0, 0.6, 2.0
LENGTH, U, WAVE, T = 40.0, 1.0, 12.0, 0.2


WIDTH = 16.0  # the 2D layer's width (y in [-8, 8] m)


def locked_layer(dim: int = 1):
    """(P, model, rhs0, drag, phys, num): the saturated layer of the module docstring (``dim`` 2:
    80 x 32 nodes per phase, side walls), its right-hand side evaluated once, and its drag
    sub-step; the velocities are the caller's to set (also tests/verification/test_two_phase_drag_2d.py)."""
    terrain = {"kind": "plane", "slope_deg": 0.0, "length": LENGTH, "cell": 0.5, "end_walls": True}
    box = {"x": [0.0, LENGTH], "thickness": H}
    if dim == 2:
        terrain.update(width=WIDTH, side_walls=True)
        box["y"] = [-0.5 * WIDTH, 0.5 * WIDTH]
    scn = load_scenario({
        "scenario": {"name": "locked-drag", "end_time": T, "dimension": dim},
        "terrain": terrain,
        "release": {"box": box, "solid_fraction": 1.0 - N_POR},
        "material": {"rho_s": RHO_S, "rho_w": RHO_W},
        "model": {"phases": 2, "rheology": {"law": "frictional", "mu": 0.5},
                  "fluid_rheology": {"law": "newtonian", "mu": 1e-3},
                  "interaction": {"law": "anderson_jackson", "V_T": 0.01, "m": 1.0},
                  "pore_pressure": {"model": "none"}},
        "numerics": {"spacing": 0.5, "smoothing": "constant", "integrator": "rk4", "stop_ke_fraction": 0.0},
    })
    scene = build_scene(scn, None)
    phys, num, P, choice = api.prepare(scn, scene)
    assert choice["phases"] == 2 and num.dim == dim
    walls = np.ascontiguousarray(scene.walls, dtype=np.float64).reshape(-1, 4)
    model = model_for(P, scene.terrain, walls, phys, num)
    model.prepare(P, 4)
    rhs0 = model.stages[0]
    model.evaluate(P, P.x, P.v, rhs0)
    model.accept(P, rhs0)
    return P, model, rhs0, Drag(model, phys, num), phys, num


def _drag_loss(dt: float, dim: int = 1) -> float:
    """max |v(T) - u| over the interior nodes after T / dt drag steps (``dim`` 2: the same
    field ``u(x)`` on the 2D layer; interior 5 m from every wall)."""
    P, model, rhs0, drag, phys, num = locked_layer(dim)
    u = U * np.sin(2.0 * math.pi * P.x[:, 0] / WAVE)
    P.v[:, 0] = u
    P.v[:, 1] = 0.0
    inc = Increment(x0=P.x.copy(), dH=np.zeros(P.n))
    for _ in range(int(round(T / dt))):
        drag(P, rhs0, inc, dt)
    mid = (P.x[:, 0] > 5.0) & (P.x[:, 0] < LENGTH - 5.0) & P.active
    if dim == 2:
        mid &= np.abs(P.x[:, 1]) < 0.5 * WIDTH - 5.0
    return float(np.hypot(P.v[mid, 0] - u[mid], P.v[mid, 1]).max())


DTS = (0.02, 0.01, 0.005)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    import numba

    from benchmarks.bench_rhs import emit, machine

    numba.set_num_threads(1)
    runs = []
    for dim in (1, 2):
        for dt in DTS:
            e = _drag_loss(dt, dim)
            runs.append({"dimension": dim, "dt_s": dt, "steps": int(round(T / dt)), "max_change_ms": e,
                         "max_change_over_U": e / U})
            print(f"{dim}D dt {dt:g} s ({runs[-1]['steps']} steps): max change {100 * e / U:.3f} % of U", flush=True)
    emit({"study": "drag_step", "machine": {**machine(), "threads": 1},
          "closed_form": "velocity field unchanged (no relative velocity): loss 0",
          "T_s": T, "U_ms": U, "wavelength_m": WAVE, "spacing_m": 0.5, "V_T": 0.01,
          "width_2d_m": WIDTH, "runs": runs}, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
