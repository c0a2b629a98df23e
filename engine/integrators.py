"""Explicit Runge-Kutta integrators with friction applied as a projection at every stage,
and the time-step rules.

Tableaux: ``euler`` (1 stage), ``heun`` (2), ``rk4`` (4, the thesis's, eq. 4.67-4.75).
Driving accelerations ``a_j`` (pressure, gravity along the terrain, curvature) are combined
by the tableau; the basal friction magnitudes ``f_j`` (deceleration along the bed) are
combined with the same weights into an impulse ``F`` that reduces the speed of the
combined velocity without ever reversing it::

    w_k = v_n + dt sum_j A_kj a_j,   F_k = dt sum_j A_kj f_j,   v_k = w_k max(0, 1 - F_k/|W_k|)
    x_k = x_n + dt sum_j A_kj v_j

(|W| is the speed along the bed of the plan velocity w). A mass whose friction exceeds
its driving force stays exactly at rest (no creep), and a moving node stops when the
friction impulse exceeds its momentum, which is how deposits form. For smooth motion the
scheme reduces to the plain Runge-Kutta method of the tableau.

Time step (``numerics.time_step``), with ``h`` the smoothing length (``hsm``), ``c = sqrt(g_p H)`` the
wave speed of the mixture depth (``cw``), ``s`` the node's speed, ``w`` its largest relative
speed to a neighbour (``vrel``) and ``a`` its acceleration, times the CFL number:

* ``thesis`` (eq. 4.76, with the force condition ``sqrt(h / |a|)`` added, which eq. 4.76
  does not have): ``min(h / (s + c), h / (2 w), sqrt(h / |a|))``;
* ``lagrangian``: ``min(h / (c + w), sqrt(h / |a|))``. The nodes move with the flow, so
  the advective speed ``s`` carries no stability limit (information crosses a node's
  support at the wave speed relative to its neighbours, ``c + w``); at 21 m/s over a wave
  speed of 4 m/s this step is about five times the thesis's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from engine.terrain import sample_point as _sample

TABLEAUX = {
    "euler": (np.zeros((1, 1)), np.array([1.0])),
    "heun": (np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([0.5, 0.5])),
    "rk4": (
        np.array([[0.0, 0, 0, 0], [0.5, 0, 0, 0], [0.0, 0.5, 0, 0], [0.0, 0, 1.0, 0]]),
        np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    ),
}

TIME_STEP_RULES = {"lagrangian": 0, "thesis": 1}


@njit(cache=True, nogil=True, fastmath=True)
def stage(x0, v0, Vst, Ast, Fst, Dst, coef, nst, dt, derivs, tx0, ty0, tdx, tdy, active, dim,
          xo, vo, dH):
    """x, v of a stage (or the step, with the weights b): x0 + dt sum_j c_j V_j and the
    friction-projected v0 + dt sum_j c_j a_j at the terrain slope of the new position;
    dH = dt sum_j c_j dH_j/dt. In 1D the cross-slope components stay 0."""
    tmp_n = x0.shape[0]
    for i in range(tmp_n):
        x = x0[i, 0]
        y = x0[i, 1]
        wx = v0[i, 0]
        wy = v0[i, 1]
        F = 0.0
        d = 0.0
        for j in range(nst):
            c = coef[j] * dt
            if c != 0.0:
                x += c * Vst[j, i, 0]
                y += c * Vst[j, i, 1]
                wx += c * Ast[j, i, 0]
                wy += c * Ast[j, i, 1]
                F += c * Fst[j, i]
                d += c * Dst[j, i]
        dH[i] = d
        if dim == 1:
            y = 0.0
            wy = 0.0
        xo[i, 0] = x
        xo[i, 1] = y
        if not active[i]:
            vo[i, 0] = 0.0
            vo[i, 1] = 0.0
            continue
        zd = np.empty(6)
        _sample(derivs, tx0, ty0, tdx, tdy, x, y, zd)
        wz = wx * zd[1] + wy * zd[2]
        speed_w = math.sqrt(wx * wx + wy * wy + wz * wz)
        if speed_w <= F or speed_w == 0.0:
            vo[i, 0] = 0.0
            vo[i, 1] = 0.0
        else:
            k = 1.0 - F / speed_w
            vo[i, 0] = wx * k
            vo[i, 1] = wy * k


class Stepper:
    """The stages of one tableau over preallocated arrays (``model.prepare`` holds the stacked
    accelerations, friction and depth rates of the stages; this holds their velocities)."""

    def __init__(self, name: str, model, P):
        A, b = TABLEAUX[name]
        self.A, self.b = A, b
        self.ns = len(b)
        self.model = model
        n = P.n
        self.Vst = np.zeros((self.ns, n, 2))
        self.xk = np.zeros((n, 2))
        self.xn = np.zeros((n, 2))
        self.vn = np.zeros((n, 2))
        self.dH = np.zeros(n)
        self._dHk = np.zeros(n)

    def step(self, P, dt: float):
        """One step from (P.x, P.v) with stage 1 already evaluated (model.stages[0]); returns
        the increment (xn, vn, dH) in the stepper's arrays. P is not changed."""
        m = self.model
        ter = m.terrain
        d = ter.derivs
        self.Vst[0][:] = P.v
        for k in range(1, self.ns):
            vk = self.Vst[k]
            stage(P.x, P.v, self.Vst, m.Ast, m.Fst, m.Dst, self.A[k], k, dt, d, ter.x0, ter.y0, ter.dx, ter.dy,
                  P.active, m.num.dim, self.xk, vk, self._dHk)
            m.evaluate(P, self.xk, vk, m.stages[k])
        stage(P.x, P.v, self.Vst, m.Ast, m.Fst, m.Dst, self.b, self.ns, dt, d, ter.x0, ter.y0, ter.dx, ter.dy,
              P.active, m.num.dim, self.xn, self.vn, self.dH)
        return self.xn, self.vn, self.dH


@njit(cache=True, nogil=True)
def time_step(hsm, gp, H_mix, speed, vrel, a, active, rule):
    """The stable step before the CFL number (see the module docstring for the rules)."""
    dt = math.inf
    for i in range(hsm.shape[0]):
        if not active[i]:
            continue
        hsm_i = hsm[i]
        gp_i = gp[i] if gp[i] > 0.0 else 0.0
        H_mix_i = H_mix[i] if H_mix[i] > 0.0 else 0.0
        cw_i = math.sqrt(gp_i * H_mix_i)
        if rule == 0:
            d1 = hsm_i / (cw_i + vrel[i] + 1e-12)
        else:
            d1 = hsm_i / (speed[i] + cw_i + 1e-12)
            d2 = 0.5 * hsm_i / (vrel[i] + 1e-12)
            if d2 < d1:
                d1 = d2
        am = math.sqrt(a[i, 0] * a[i, 0] + a[i, 1] * a[i, 1])
        d3 = math.sqrt(hsm_i / (am + 1e-12))
        if d3 < d1:
            d1 = d3
        if d1 < dt:
            dt = d1
    return dt
