"""The 2D interaction drag step against its closed form, and its least-squares guards
(engine/twophase.py ``velocity_gradient``, ``drag_exchange``; engine/substeps.py ``Drag``).

Closed form: the drag of thesis eq. 3.174 is ``C h (v_w - v_s)``, a force on the relative
velocity of the two phases at the same point. Both phases carrying the same velocity field have
no relative velocity anywhere, so the drag alone leaves the field unchanged over any time: the
exact result of ``T / dt`` drag sub-steps is the field they started from, for any dt.

Set-up: a saturated 2D layer on flat ground, 40 m x 16 m (end and side walls), h = 2 m, porosity
0.6, 0.5 m lattice (both phases on the same lattice), the locked drag of V_T = 0.01 m/s
(tau = 0.6 ms << dt), both phases carrying ``U sin(2 pi x / 12 m)`` (U = 1 m/s) either along x
(a compression) or along y (a shear); the drag step alone, positions fixed, 20 steps of
dt = 0.01 s. Measured over the interior nodes (5 m from every wall): the largest length of a
node's velocity change, over U.

The pairwise exchange relaxes ``v_j - v_i`` of a solid and a fluid node a kernel length apart.
Uncorrected (G = 0: what the 2D drag did before), a locked drag moves each node most of the way
to the other phase's kernel mean at every step, a numerical velocity diffusion ~ h^2 / dt: 10 /
20 steps change the field by 8.3 / 15.7 % of U (measured on that code; 28.7 % at 40 steps): the
change is proportional to the number of steps, so it diverges as dt -> 0. With the pairs' local
relative velocity ``v_j - v_i - Gbar (x_j - x_i)`` only the field's cubic part is relaxed:
measured 0.23 / 0.45 % (0.90 % at 40 steps; still per step, but 34 times less). Asserted: below
0.5 / 1.0 % (the old code gives 16 times either). The drag acts on each velocity
component alike, so the shear case gives the same figures; it runs the gradient's other column.

The guards: where a node's own-phase neighbours lie nearly on a line, the least-squares matrix
``M`` is near-singular and the gradient across the line is fitted to the velocities' scatter over
a tiny offset. ``velocity_gradient`` sets G = 0 there (``det(M) <= 0.25 (tr(M) / 2)^2``), and
``drag_exchange`` limits each pair's offset to ``|Gbar d| <= |v_j - v_i|`` in 2D.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.bench_drag_step import locked_layer
from engine import twophase
from engine.kernels import support
from engine.substeps import Increment

RHO_S, RHO_W, N_POR, H = 2500.0, 1000.0, 0.6, 2.0
LENGTH, WIDTH, U, WAVE = 40.0, 16.0, 1.0, 12.0
MARGIN = 5.0


def _layer_2d():
    """(P, model, rhs0, drag, phys, num) of the locked 2D two-phase layer after one evaluation
    (the benchmark's layer: 40 m x 16 m, 0.5 m lattice, side walls, V_T = 0.01 m/s)."""
    return locked_layer(2)


def _shared_field_change(component: int, steps: int, dt: float = 0.01) -> tuple[float, int]:
    """max |v(T) - v(0)| / U over the interior after ``steps`` drag steps of the shared field."""
    P, model, rhs0, drag, phys, num = _layer_2d()
    P.v[:] = 0.0
    P.v[:, component] = U * np.sin(2.0 * math.pi * P.x[:, 0] / WAVE)
    v0 = P.v.copy()
    inc = Increment(x0=P.x.copy(), dH=np.zeros(P.n))
    for _ in range(steps):
        drag(P, rhs0, inc, dt)
    mid = ((P.x[:, 0] > MARGIN) & (P.x[:, 0] < LENGTH - MARGIN) & (np.abs(P.x[:, 1]) < 0.5 * WIDTH - MARGIN)
           & P.active)
    return float(np.linalg.norm(P.v[mid] - v0[mid], axis=1).max()) / U, int(mid.sum())


@pytest.mark.parametrize("component", [0, 1], ids=["along_x", "shear_y"])
def test_locked_drag_leaves_a_shared_2d_field_unchanged(component):
    """Closed form: no relative velocity, so no change. 20 locked drag steps (dt = 0.01 s) must
    change the shared field by less than 1.0 % of U on the interior (measured 0.45 %; the
    uncorrected pairwise difference, G = 0, gives 15.7 %), and 10 steps by less than 0.5 %
    (measured 0.23 %; uncorrected 8.3 %)."""
    e20, n_mid = _shared_field_change(component, 20)
    assert n_mid >= 2 * 60 * 12  # both phases, 30 m x 6 m of 0.5 m lattice
    assert e20 < 0.010, f"20 locked drag steps changed the shared field by {100 * e20:.2f} % of U"
    e10, _ = _shared_field_change(component, 10)
    assert e10 < 0.005, f"10 locked drag steps changed the shared field by {100 * e10:.2f} % of U"


# --------------------------------------------------------------------------- the guards
def _neighbours(x, hsm, kernel_id):
    """CSR all-pairs neighbour list (off, nbr) within the kernel support (self excluded)."""
    sup = support(kernel_id)
    n = len(x)
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    lists = [[j for j in range(n) if j != i and d[i, j] < sup * hsm[i]] for i in range(n)]
    off = np.zeros(n + 1, np.int64)
    off[1:] = np.cumsum([len(a) for a in lists])
    return off, np.array([j for a in lists for j in a], np.int64)


def _line(angle_deg: float, jitter: float, n: int = 11, spacing: float = 0.5, seed: int = 3):
    """A thin solid front: the solid's nodes on a line at ``angle_deg`` to x, every other one moved
    across it by ``jitter`` m, inside the fluid's three rows of the same spacing (0.5 m either
    side of the line and on it); velocities: a linear field along the line (0.5 1/s) plus a
    1 cm/s scatter, the phases' different."""
    rng = np.random.default_rng(seed)
    s = (np.arange(n) - n // 2) * spacing
    a = math.radians(angle_deg)
    t, nrm = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    xs = s[:, None] * t + (jitter * (np.arange(n) % 2))[:, None] * nrm
    xw = np.vstack([s[:, None] * t + c * nrm for c in (-spacing, 0.0, spacing)])
    x = np.ascontiguousarray(np.vstack([xs, xw]))
    phase = np.array([0] * n + [1] * len(xw), np.int8)
    along = x @ t
    v = 0.5 * along[:, None] * t + rng.normal(0.0, 0.01, (len(x), 2))
    return x, phase, np.ascontiguousarray(v)


def _gradients(x, phase, v, hsm_val=0.65, kernel_id=None):
    """G of velocity_gradient (the cubic kernel, support 2 hsm = 1.3 m: partners 0.5 and 1 m away)."""
    from engine.kernels import KERNELS

    kernel_id = KERNELS["cubic"] if kernel_id is None else kernel_id
    n = len(x)
    hsm = np.full(n, hsm_val)
    off, nbr = _neighbours(x, hsm, kernel_id)
    G = np.zeros((n, 2, 2))
    twophase.velocity_gradient(x, v, hsm, phase, np.ones(n, np.bool_), n, kernel_id, 2, off, nbr, G)
    return G, hsm, off, nbr, kernel_id


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 90.0])
def test_gradient_is_zero_where_own_phase_neighbours_lie_on_a_line(angle_deg):
    """A solid node whose own-phase neighbours lie on a line up to a 1 mm scatter across it (at 0,
    30 and 90 deg to x) gets G = 0 exactly (M's eigenvalue ratio ~ 1e-5, under the guard's 0.072).
    Without the guard the gradient across the line is the velocities' 1 cm/s scatter over the 1
    mm offset: 31-36 1/s measured (asserted > 1 1/s: the old threshold, det(M) <= 1e-12 mxx myy,
    lets it through; at 0 and 90 deg so does det(M) <= 0.25 mxx myy, the offsets being
    uncorrelated). The fluid's three rows keep their gradient (control): along the line 0.5 1/s
    within the scatter's 0.05 1/s."""
    x, phase, v = _line(angle_deg, 1e-3)
    G, hsm, off, nbr, kid = _gradients(x, phase, v)
    solid = phase == 0
    assert np.all(G[solid] == 0.0), f"largest |G| = {np.abs(G[solid]).max():.3g} 1/s on a nearly collinear line"
    assert np.abs(_raw_gradient(x, phase, v, hsm, off, nbr, kid)[solid]).max() > 1.0
    a = math.radians(angle_deg)
    t = np.array([math.cos(a), math.sin(a)])
    mid_row = (~solid) & (np.abs(x @ np.array([-t[1], t[0]])) < 1e-9) & (np.abs(x @ t) < 1.5)
    assert mid_row.sum() == 5
    g_along = np.einsum("a,nab,b->n", t, G[mid_row], t)
    assert np.abs(g_along - 0.5).max() < 0.05, g_along


def test_gradient_is_exact_for_a_linear_field_on_a_lattice():
    """Control for the guard: a 7 x 7 lattice (0.5 m) carrying v = A x, A = [[0.3, -0.2], [0.1,
    0.5]] 1/s: every node with neighbours on both sides gets G = A within 1e-12 (the least squares
    is exact for a linear field), the guard leaves it alone."""
    g = (np.arange(7) - 3) * 0.5
    xs = np.array([(a, b) for a in g for b in g])
    x = np.ascontiguousarray(np.vstack([xs, xs]))
    phase = np.array([0] * len(xs) + [1] * len(xs), np.int8)
    A = np.array([[0.3, -0.2], [0.1, 0.5]])
    v = np.ascontiguousarray(x @ A.T)
    G, *_ = _gradients(x, phase, v)
    inner = np.all(np.abs(x) < 1.0 - 1e-9, axis=1)
    assert inner.sum() == 2 * 9
    assert np.abs(G[inner] - A).max() < 1e-12


def _drag_step(x, phase, v, G, hsm, off, nbr, kernel_id, dt=0.01, limit=True):
    """One locked drag exchange (V_T = 0.01 m/s, porosity 0.6, h = 2 m) over dt: the new v."""
    from engine.config import load_scenario as _ls
    from engine.law_params import DRAG

    n = len(x)
    scn = _ls({"scenario": {"end_time": 1.0, "dimension": 2},
               "terrain": {"kind": "plane", "length": 10.0, "width": 10.0},
               "release": {"box": {"x": [1.0, 2.0], "y": [-1.0, 1.0], "thickness": H}, "solid_fraction": 0.4},
               "model": {"phases": 2, "interaction": {"law": "anderson_jackson", "V_T": 0.01, "m": 1.0},
                         "fluid_rheology": {"law": "newtonian", "mu": 1e-3}}})
    law = DRAG[scn.model.interaction.law]
    params = DRAG.pack(scn.model.interaction, RHO_S, RHO_W, 9.81)
    active = np.ones(n, np.bool_)
    area = np.full(n, 0.25)
    vol = area * np.where(phase == 0, (1 - N_POR) * H, N_POR * H)
    mass = np.where(phase == 0, RHO_S, RHO_W) * vol
    H_mix, por = np.full(n, H), np.full(n, N_POR)
    k_tot, cnt = np.zeros(n), np.zeros(n, np.int64)
    pj, k_pair = np.zeros(len(nbr) + 1, np.int32), np.zeros(len(nbr) + 1)
    F_tot, F_max = np.zeros(n), np.zeros(n)
    twophase.drag_totals(x, area, H_mix, por, hsm, phase, active, n, kernel_id, 2, law.law_id, params, 1.0,
                         off, nbr, k_tot, pj, k_pair, cnt)
    assert k_tot.min() > 0.0
    twophase.drag_fractions(mass, active, n, k_tot, dt, off, pj, k_pair, cnt, F_tot)
    twophase.drag_fmax(active, n, k_tot, F_tot, off, pj, cnt, F_max)
    dv, imp = np.zeros((n, 2)), np.zeros((n, 2))
    twophase.drag_exchange(x, v, v, False, G, limit, mass, active, n, k_tot, F_tot, F_max, dt, off, pj, k_pair,
                           cnt, dv, imp)
    mom = (mass[:, None] * dv).sum(axis=0)
    assert np.abs(mom).max() <= 1e-12 * (mass[:, None] * np.abs(v)).sum()
    return v + dv


@pytest.mark.parametrize("angle_deg", [0.0, 30.0])
def test_no_spike_on_a_nearly_collinear_line(angle_deg):
    """One locked drag step on the thin solid front above: no node's velocity changes by more
    than twice the largest raw difference to its partners, ``|dv_i| <= 2 max_j |v_j - v_i|``
    (the bound the offset limit gives: |w_ij| <= 2 |v_j - v_i| and the pair limiter's fractions
    sum to at most 1), where the largest raw difference is 0.54 m/s (measured changes 0.03-0.04
    m/s, 0.06-0.07 of the node's raw difference). Checked three ways: the
    guarded gradient with the limit (as ``substeps.Drag`` runs in 2D); the unguarded gradient (the
    old threshold) with the limit: the limit alone holds it; and, as the set-up's control, the
    unguarded gradient without the limit, which must spike past the bound (measured 1.74 m/s,
    3.4 times the node's raw difference: the fluid partners 0.5 m across the line take the
    solid's 31-36 1/s gradient across it)."""
    x, phase, v = _line(angle_deg, 1e-3)
    G, hsm, off, nbr, kid = _gradients(x, phase, v)
    raw = np.array([np.linalg.norm(v[[j for j in nbr[off[i]:off[i + 1]] if phase[j] != phase[i]]] - v[i],
                                   axis=1).max() for i in range(len(x))])
    v1 = _drag_step(x, phase, v, G, hsm, off, nbr, kid)
    assert np.all(np.isfinite(v1))
    ch = np.linalg.norm(v1 - v, axis=1)
    assert np.all(ch <= 2.0 * raw), f"guarded: change {ch.max():.3g} m/s, bound {2 * raw[ch.argmax()]:.3g}"
    Gbad = _raw_gradient(x, phase, v, hsm, off, nbr, kid)
    ch = np.linalg.norm(_drag_step(x, phase, v, Gbad, hsm, off, nbr, kid) - v, axis=1)
    assert np.all(ch <= 2.0 * raw), f"limit alone: change {ch.max():.3g} m/s, bound {2 * raw[ch.argmax()]:.3g}"
    ch = np.linalg.norm(_drag_step(x, phase, v, Gbad, hsm, off, nbr, kid, limit=False) - v, axis=1)
    assert np.any(ch > 2.0 * raw), f"control: the unguarded, unlimited step did not spike ({ch.max():.3g} m/s)"


def _raw_gradient(x, phase, v, hsm, off, nbr, kernel_id):
    """The own-phase least-squares gradient without velocity_gradient's guard (numpy)."""
    from engine.kernels import W_dW

    n = len(x)
    G = np.zeros((n, 2, 2))
    for i in range(n):
        M, B = np.zeros((2, 2)), np.zeros((2, 2))
        for j in nbr[off[i]:off[i + 1]]:
            if phase[j] != phase[i]:
                continue
            d = x[j] - x[i]
            r = float(np.hypot(*d))
            hij = 0.5 * (hsm[i] + hsm[j])
            if r == 0.0 or r >= support(kernel_id) * hij:
                continue
            w = -W_dW(kernel_id, r, hij, 2)[1] / r
            M += w * np.outer(d, d)
            B += w * np.outer(v[j] - v[i], d)
        if np.linalg.det(M) > 1e-12 * M[0, 0] * M[1, 1]:
            G[i] = B @ np.linalg.inv(M)
    return G
