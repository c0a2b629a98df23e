"""Robustness corners of the FD pore-pressure columns (engine/fd_column.py, eq. 4.53, 5.2).

Requirement: no NaN, and no negative-going oscillation beyond 1e-6 of the initial value,
for c_v in [1e-9, 10] m2/s, h in [1 mm, 20 m], dt in [1e-4, 0.1] s, including the stiff
corner c_v = 10, h = 1 mm, dt = 0.1 (r = c_v dt / (h^2 dzeta^2) ~ 1.6e9 at nz = 41).
The start is the worst case: a uniform liquefied excess p0 = rho'g h with p = 0 at the
surface (a jump), and over a drained base the Dirichlet jump to -rho_w g h as well.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from engine import fd_column as fd

NZ = 41
NSTEPS = 200
RHO_PRIME_G = 1.0e4  # rho' g_n, Pa/m
RHO_W_G = 9810.0  # rho_w g_n, Pa/m

CASES = list(
    itertools.product(
        (1e-9, 1e-3, 10.0),  # c_v, m2/s
        (1e-3, 1.0, 20.0),  # h, m
        (1e-4, 0.1),  # dt, s
        (False, True),  # drained base
    )
)


def _ids(case):
    c_v, h, dt, drained = case
    return f"cv{c_v:g}-h{h:g}-dt{dt:g}-{'drained' if drained else 'imperm'}"


def _run(c_v, h, dt, drained, scheme, theta, nsteps=NSTEPS):
    one = np.ones(1)
    hh = h * one
    n = 0.35 * one
    p0 = RHO_PRIME_G * h
    p = np.full((1, NZ), p0)
    p[0, -1] = 0.0
    out = np.empty_like(p)
    lo, hi = np.inf, -np.inf
    for _ in range(nsteps):
        fd.fd_step(
            p,
            hh,
            hh,
            n,
            n,
            c_v * one,
            1.0e6 * one,
            RHO_PRIME_G * one,
            RHO_W_G * one,
            np.array([drained]),
            dt,
            scheme,
            theta,
            out,
        )
        p, out = out, p
        assert np.all(np.isfinite(p))
        lo, hi = min(lo, p.min()), max(hi, p.max())
    return p0, lo, hi


def _check_bounds(p0, lo, hi, h, drained):
    floor = -RHO_W_G * h if drained else 0.0
    assert lo >= floor - 1e-6 * abs(p0), (lo, floor)
    assert hi <= p0 * (1.0 + 1e-6), (hi, p0)


@pytest.mark.parametrize("scheme,theta", [(fd.AUTO, 0.5), (fd.THETA, 1.0)], ids=["auto", "theta1"])
@pytest.mark.parametrize("case", CASES, ids=[_ids(c) for c in CASES])
def test_no_nan_no_undershoot(case, scheme, theta):
    """200 steps: finite, min(p) >= floor - 1e-6 p0, max(p) <= p0 (1 + 1e-6).

    floor = 0 (impermeable base) or -rho_w g h (drained base, eq. 5.2). AUTO uses its
    positivity rule (FTCS / CN / implicit Euler by r); THETA with theta = 1 is implicit
    Euler everywhere.
    """
    c_v, h, dt, drained = case
    p0, lo, hi = _run(c_v, h, dt, drained, scheme, theta)
    _check_bounds(p0, lo, hi, h, drained)


@pytest.mark.parametrize("case", CASES, ids=[_ids(c) for c in CASES])
def test_ftcs_inside_its_bound(case):
    """FTCS at dt = min(dt, ftcs_stable_dt): same bounds as above (r <= 1/2 is monotone)."""
    c_v, h, dt, drained = case
    dt = min(dt, fd.ftcs_stable_dt(np.array([h]), np.array([c_v]), NZ))
    p0, lo, hi = _run(c_v, h, dt, drained, fd.FTCS, 0.0, nsteps=50)
    _check_bounds(p0, lo, hi, h, drained)


def test_crank_nicolson_honoured_when_asked():
    """THETA with theta = 0.5 is not silently replaced: at r >> 1 on a jump it rings
    (sign-alternating near the surface), which is why AUTO falls back to implicit Euler."""
    one = np.ones(1)
    p = np.full((1, NZ), 1.0)
    p[0, -1] = 0.0
    out = np.empty_like(p)
    args = (
        one,
        one,
        0 * one,
        0 * one,
        10.0 * one,
        0 * one,
        0 * one,
        0 * one,
        np.array([False]),
        1.0,
    )
    fd.fd_step(p, *args, fd.THETA, 0.5, out)
    assert out.min() < -0.1
    fd.fd_step(p, *args, fd.AUTO, 0.5, out)
    assert out.min() >= 0.0


def test_vanishing_depth_goes_to_equilibrium():
    """h_new < H_MIN: column set to 0 (impermeable) or -rho_w g h (1 - zeta) (drained)."""
    n = 2
    p = np.full((n, NZ), 5.0e3)
    out = np.full_like(p, np.nan)
    h_old = np.array([1.0, 1.0])
    h_new = np.array([1e-7, 0.0])
    one = np.ones(n)
    fd.fd_step(
        p,
        h_old,
        h_new,
        0.3 * one,
        0.3 * one,
        10.0 * one,
        1e6 * one,
        RHO_PRIME_G * one,
        RHO_W_G * one,
        np.array([False, True]),
        0.1,
        fd.AUTO,
        0.5,
        out,
    )
    assert np.all(out[0] == 0.0)
    assert np.all(out[1] == 0.0)  # h = 0 -> drained equilibrium is 0 too
    assert fd.ftcs_stable_dt(h_new, 10.0 * one, NZ) == np.inf


def test_in_place_step_equals_out_of_place():
    """out may be p itself (each row is read into scratch before it is written)."""
    rng = np.random.default_rng(1)
    n = 300  # more than one parallel chunk
    p = rng.uniform(0, 1e4, (n, NZ))
    p[:, -1] = 0.0
    h = rng.uniform(0.01, 5.0, n)
    c_v = 10.0 ** rng.uniform(-6, 1, n)
    one = np.ones(n)
    drained = rng.random(n) < 0.5
    args = (
        h,
        h * 1.01,
        0.3 * one,
        0.29 * one,
        c_v,
        1e6 * one,
        RHO_PRIME_G * one,
        RHO_W_G * one,
        drained,
        0.01,
        fd.AUTO,
        0.5,
    )
    out = np.empty_like(p)
    fd.fd_step(p, *args, out)
    fd.fd_step(p, *args, p)
    assert np.array_equal(out, p)


def test_helpers():
    """init_profile, basal / basal_excess, ftcs_stable_dt, and argument checks."""
    pb = np.array([1.0, -2.0])
    prof = np.empty((2, 5))
    fd.init_profile(pb, 5, prof)
    z = np.linspace(0, 1, 5)
    assert np.allclose(prof, pb[:, None] * np.cos(np.pi * z / 2)[None, :], atol=1e-15)
    assert np.all(prof[:, -1] == 0.0)
    assert np.array_equal(fd.basal(prof), pb)
    b = np.empty(2)
    fd.basal_excess(prof, b)
    assert np.array_equal(b, pb)
    h = np.array([2.0, 0.5])
    c_v = np.array([1e-3, 0.0])
    assert fd.ftcs_stable_dt(h, c_v, 5) == pytest.approx(4.0 / 16 / 2e-3)
    one = np.ones(2)
    for scheme, fd_theta in ((3, 0.5), (1, 1.5)):  # an unknown scheme id, theta outside [0, 1]
        with pytest.raises(ValueError):
            fd.fd_step(prof, one, one, 0 * one, 0 * one, one, one, one, one, np.array([False, False]),
                       0.1, scheme, fd_theta, np.empty_like(prof))
