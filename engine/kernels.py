"""SPH kernels and their radial derivatives, normalized in 1D and 2D (thesis 4.2, eq. 4.14).

``kernel_id``: 0 cubic spline (support 2 h), 1 the thesis's "quartic spline" of eq. 4.14
(the fifth-degree spline of Morris, support 3 h, C = 1/120 in 1D and 7/(478 pi) in 2D),
2 Gaussian cut at 3 h (renormalized over its truncated support).
All functions take ``q = r / hsm`` (``hsm`` the smoothing length) and ``dim`` and return W (1/m^dim) or dW/dr.
"""

from __future__ import annotations

import math

from numba import njit

KERNELS = {"cubic": 0, "quartic": 1, "gaussian": 2}
SUPPORT = {0: 2.0, 1: 3.0, 2: 3.0}

# Gaussian truncated at q = 3: normalizations of the truncated integral.
_ERF3 = math.erf(3.0)
_G2 = 1.0 - math.exp(-9.0)


@njit(cache=True, inline="always")
def support(kernel_id):
    return 2.0 if kernel_id == 0 else 3.0


@njit(cache=True, inline="always")
def norm(kernel_id, hsm, dim):
    if kernel_id == 0:
        return 2.0 / (3.0 * hsm) if dim == 1 else 10.0 / (7.0 * math.pi * hsm * hsm)
    elif kernel_id == 1:
        return 1.0 / (120.0 * hsm) if dim == 1 else 7.0 / (478.0 * math.pi * hsm * hsm)
    else:
        return 1.0 / (math.sqrt(math.pi) * hsm * _ERF3) if dim == 1 else 1.0 / (math.pi * hsm * hsm * _G2)


@njit(cache=True, inline="always")
def w_q(kernel_id, q):
    """Unnormalized shape f(q)."""
    if kernel_id == 0:
        if q < 1.0:
            return 1.0 - 1.5 * q * q + 0.75 * q * q * q
        elif q < 2.0:
            t = 2.0 - q
            return 0.25 * t * t * t
        return 0.0
    elif kernel_id == 1:
        if q < 3.0:
            a = (3.0 - q) ** 5
            if q < 2.0:
                a -= 6.0 * (2.0 - q) ** 5
                if q < 1.0:
                    a += 15.0 * (1.0 - q) ** 5
            return a
        return 0.0
    else:
        if q < 3.0:
            return math.exp(-q * q)
        return 0.0


@njit(cache=True, inline="always")
def dw_q(kernel_id, q):
    """d f / d q."""
    if kernel_id == 0:
        if q < 1.0:
            return -3.0 * q + 2.25 * q * q
        elif q < 2.0:
            t = 2.0 - q
            return -0.75 * t * t
        return 0.0
    elif kernel_id == 1:
        if q < 3.0:
            a = -5.0 * (3.0 - q) ** 4
            if q < 2.0:
                a += 30.0 * (2.0 - q) ** 4
                if q < 1.0:
                    a -= 75.0 * (1.0 - q) ** 4
            return a
        return 0.0
    else:
        if q < 3.0:
            return -2.0 * q * math.exp(-q * q)
        return 0.0


@njit(cache=True, inline="always")
def W(kernel_id, r, hsm, dim):
    return norm(kernel_id, hsm, dim) * w_q(kernel_id, r / hsm)


@njit(cache=True, inline="always")
def dWdr(kernel_id, r, hsm, dim):
    return norm(kernel_id, hsm, dim) * dw_q(kernel_id, r / hsm) / hsm


@njit(cache=True, inline="always")
def W_dW(kernel_id, r, hsm, dim):
    """(W, dW/dr) at r with one normalization and one division (the depth pass needs both)."""
    inv_hsm = 1.0 / hsm
    if kernel_id == 0:
        c = 2.0 / 3.0 if dim == 1 else 10.0 / (7.0 * math.pi)
    elif kernel_id == 1:
        c = 1.0 / 120.0 if dim == 1 else 7.0 / (478.0 * math.pi)
    else:
        c = 1.0 / (math.sqrt(math.pi) * _ERF3) if dim == 1 else 1.0 / (math.pi * _G2)
    nrm = c * inv_hsm if dim == 1 else c * inv_hsm * inv_hsm
    q = r * inv_hsm
    return nrm * w_q(kernel_id, q), nrm * inv_hsm * dw_q(kernel_id, q)


def lattice_sum(kernel_id: int, dim: int, factor: float) -> float:
    """Sum of W over a regular lattice of unit spacing with h = factor (the discrete
    partition of unity of the initial node lattice; 1 for an exact quadrature)."""
    import numpy as np

    sup = SUPPORT[kernel_id] * factor
    k = int(math.ceil(sup)) + 1
    r = np.arange(-k, k + 1, dtype=np.float64)
    if dim == 1:
        d = np.abs(r)
    else:
        X, Y = np.meshgrid(r, r)
        d = np.hypot(X, Y).ravel()
    return float(sum(W(kernel_id, float(q), factor, dim) for q in d))
