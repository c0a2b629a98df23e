"""SPH kernels (cubic, quartic, Gaussian): normalized in 1D and 2D, gradients consistent.

Closed forms: integral of W over its support = 1 (1D: 2 int_0^R W dr; 2D: 2 pi int_0^R W r dr),
checked by quadrature to 1e-6; dW/dr equals the derivative of W to 1e-6 (central differences);
W is non-negative and vanishes at the support radius.
"""

import math

import numpy as np
import pytest

from engine.kernels import KERNELS, SUPPORT, W, dWdr, lattice_sum


def _quad(f, a, b, n=200001):
    x = np.linspace(a, b, n)
    y = np.array([f(t) for t in x])
    return float(np.trapezoid(y, x))


@pytest.mark.parametrize("name", sorted(KERNELS))
@pytest.mark.parametrize("dim", [1, 2])
@pytest.mark.parametrize("h", [0.3, 1.7])
def test_normalized(name, dim, h):
    k = KERNELS[name]
    R = SUPPORT[k] * h
    if dim == 1:
        integral = 2 * _quad(lambda r: W(k, r, h, 1), 0.0, R)
    else:
        integral = 2 * math.pi * _quad(lambda r: W(k, r, h, 2) * r, 0.0, R)
    assert abs(integral - 1.0) < 1e-6


@pytest.mark.parametrize("name", sorted(KERNELS))
@pytest.mark.parametrize("dim", [1, 2])
def test_gradient_and_support(name, dim):
    k = KERNELS[name]
    h = 0.8
    R = SUPPORT[k] * h
    for r in np.linspace(0.05, R - 0.05, 23):
        d = 1e-6
        num = (W(k, r + d, h, dim) - W(k, r - d, h, dim)) / (2 * d)
        assert abs(dWdr(k, r, h, dim) - num) < 1e-6 * max(1.0, abs(num)) / h ** dim
        assert W(k, r, h, dim) >= 0.0
    assert W(k, R, h, dim) == 0.0 and W(k, R * 1.01, h, dim) == 0.0


def test_lattice_sum_of_cubic_1d():
    """The cubic spline's discrete partition of unity on a lattice with h = 1.3 spacing is
    1.0035 in 1D (the engine divides the summed depth by it) and exact for h = 1 or 2."""
    assert abs(lattice_sum(0, 1, 1.3) - 1.0034662651867932) < 1e-12
    assert abs(lattice_sum(0, 1, 1.0) - 1.0) < 1e-12
    assert abs(lattice_sum(0, 1, 2.0) - 1.0) < 1e-12
