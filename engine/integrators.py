"""Explicit Runge-Kutta integrators with friction applied as a projection at every stage.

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
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

TABLEAUX = {
    "euler": (np.zeros((1, 1)), np.array([1.0])),
    "heun": (np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([0.5, 0.5])),
    "rk4": (
        np.array([[0.0, 0, 0, 0], [0.5, 0, 0, 0], [0.0, 0.5, 0, 0], [0.0, 0, 1.0, 0]]),
        np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    ),
}


@njit(parallel=True, cache=True)
def project_friction(w, F, grad, active, out):
    """out = w reduced in bed-parallel speed by the impulse F (>= 0), never reversed."""
    for i in prange(w.shape[0]):
        if not active[i]:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            continue
        wx = w[i, 0]
        wy = w[i, 1]
        wz = wx * grad[i, 0] + wy * grad[i, 1]
        s = math.sqrt(wx * wx + wy * wy + wz * wz)
        if s <= F[i] or s == 0.0:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
        else:
            k = 1.0 - F[i] / s
            out[i, 0] = wx * k
            out[i, 1] = wy * k
