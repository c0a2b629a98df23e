"""Verification of the FD pore-pressure columns (engine/fd_column.py; thesis eq. 4.53, 5.2).

Every test states its closed form and tolerance and asserts it. Units: SI throughout.
"""

from __future__ import annotations

import numpy as np
import pytest

from engine import fd_column as fd

N_TERMS = 400  # Terzaghi series terms: exp(-M^2 T_v) < 1e-300 beyond this for T_v >= 0.05


# --------------------------------------------------------------------------- helpers
def terzaghi_U(T_v: float) -> float:
    """Average degree of consolidation U(T_v) = 1 - sum_m 2/M^2 exp(-M^2 T_v), M = (2m+1) pi/2."""
    M = (2 * np.arange(N_TERMS) + 1) * np.pi / 2
    return float(1.0 - np.sum(2.0 / M**2 * np.exp(-(M**2) * T_v)))


def terzaghi_profile(Z: np.ndarray, T_v: float) -> np.ndarray:
    """p/p0 = sum_m 2/M sin(M Z) exp(-M^2 T_v); Z = distance from the drained boundary / H."""
    M = ((2 * np.arange(N_TERMS) + 1) * np.pi / 2)[:, None]
    return np.sum(2.0 / M * np.sin(M * Z[None, :]) * np.exp(-(M**2) * T_v), axis=0)


def average_degree_of_consolidation(p: np.ndarray, p0: float) -> float:
    """U = 1 - mean(p)/p0 over zeta in [0, 1], trapezoid rule."""
    z = np.linspace(0.0, 1.0, p.shape[-1])
    return float(1.0 - np.trapezoid(p, z) / p0)


class Column:
    """One node's column with constant everything except what a test changes."""

    def __init__(self, nz, h, c_v, drained=False, rho_w_g=0.0, rho_prime_g=0.0, E_m=0.0, n=0.3):
        self.nz = nz
        self.p = np.zeros((1, nz))
        self.out = np.empty((1, nz))
        one = np.ones(1)
        self.h = h * one
        self.n = n * one
        self.c_v = c_v * one
        self.E_m = E_m * one
        self.rho_prime_g = rho_prime_g * one
        self.rho_w_g = rho_w_g * one
        self.drained = np.array([drained])

    def step(self, dt, scheme, theta=0.5, h_new=None, n_new=None):
        h_new = self.h if h_new is None else np.array([h_new], dtype=float)
        n_new = self.n if n_new is None else np.array([n_new], dtype=float)
        fd.fd_step(
            self.p,
            self.h,
            h_new,
            self.n,
            n_new,
            self.c_v,
            self.E_m,
            self.rho_prime_g,
            self.rho_w_g,
            self.drained,
            dt,
            scheme,
            theta,
            self.out,
        )
        self.p, self.out = self.out, self.p
        self.h, self.n = h_new.copy(), n_new.copy()

    def advance(self, t_span, dt_max, scheme, theta=0.5):
        """Advance by t_span in equal steps no larger than dt_max."""
        nst = max(1, int(np.ceil(t_span / dt_max - 1e-9)))
        for _ in range(nst):
            self.step(t_span / nst, scheme, theta)


def r_to_dt(r, h, c_v, nz):
    return r * h * h / (c_v * (nz - 1) ** 2)


# --------------------------------------------------------------------------- Terzaghi
def test_terzaghi_series_helper():
    """The series gives U = 50 % at T_v = 0.1967 and 90 % at T_v = 0.8481 (to 1e-4)."""
    assert abs(terzaghi_U(0.1967) - 0.5) < 1e-4
    assert abs(terzaghi_U(0.8481) - 0.9) < 1e-4
    # the profile series starts uniform (away from the drained boundary)
    Z = np.linspace(0.2, 1.0, 9)
    assert np.max(np.abs(terzaghi_profile(Z, 1e-4) - 1.0)) < 1e-3


T_VS = (0.05, 0.2, 0.5, 1.0)


@pytest.mark.parametrize(
    "scheme,theta,r",
    [(fd.FTCS, 0.0, 0.4), (fd.THETA, 0.5, 1.0)],
    ids=["FTCS", "CN"],
)
@pytest.mark.parametrize("drainage", ["single", "double"])
def test_terzaghi_consolidation(scheme, theta, r, drainage):
    """Static layer, uniform initial excess p0 (p = 0 at the surface at t = 0+), no source.

    single: impermeable base, drainage path H = h, Z = 1 - zeta.
    double: drained base with rho_w g = 0 (so p_base = 0), H = h / 2, Z = 2 zeta (the series
    is symmetric about Z = 1).
    Closed form (Terzaghi): U(T_v) = 1 - sum 2/M^2 exp(-M^2 T_v), T_v = c_v t / H^2, and
    p/p0 = sum 2/M sin(M Z) exp(-M^2 T_v), M = (2m+1) pi/2.
    Tolerances: |U_FD - U| <= 0.01 and max|p_FD - p| <= 2 % of max(p) at T_v = 0.05, 0.2,
    0.5, 1.0; nz = 41, r = c_v dt/(h^2 dzeta^2) = 0.4 (FTCS) or 1.0 (Crank-Nicolson).
    """
    nz, h, c_v, p0 = 41, 2.0, 1.0e-2, 5.0e3
    double = drainage == "double"
    H = h / 2 if double else h
    col = Column(nz, h, c_v, drained=double, rho_w_g=0.0)
    col.p[0, :] = p0
    col.p[0, -1] = 0.0
    z = np.linspace(0.0, 1.0, nz)
    Z = 2 * z if double else 1 - z
    dt = r_to_dt(r, h, c_v, nz)
    t = 0.0
    for T_v in T_VS:
        t_next = T_v * H * H / c_v
        col.advance(t_next - t, dt, scheme, theta)
        t = t_next
        U_err = average_degree_of_consolidation(col.p[0], p0) - terzaghi_U(T_v)
        p_ex = p0 * terzaghi_profile(Z, T_v)
        prof_err = np.max(np.abs(col.p[0] - p_ex)) / np.max(p_ex)
        assert abs(U_err) <= 0.01, (T_v, U_err)
        assert prof_err <= 0.02, (T_v, prof_err)


# --------------------------------------------------------------------------- FTCS eigenmode
def test_ftcs_exact_discrete_decay_of_cosine_mode():
    """FTCS on p = cos(pi/2 zeta_k), impermeable base (ghost p[-1] = p[1]), p = 0 at surface.

    The discrete cosine is an exact eigenvector of the discrete operator, so after n steps
    p_k = g^n cos(pi/2 zeta_k), g = 1 - 4 r sin^2(pi dzeta / 4), r = 0.45 <= 1/2.
    Tolerance: max_k |p_k - g^n cos_k| / g^n <= 1e-10 after 400 steps.
    """
    nz, h, c_v, r = 41, 1.5, 1.0e-3, 0.45
    dz = 1.0 / (nz - 1)
    col = Column(nz, h, c_v)
    fd.init_profile(np.ones(1), nz, col.p)
    v = col.p[0].copy()
    dt = r_to_dt(r, h, c_v, nz)
    g = 1.0 - 4.0 * r * np.sin(np.pi * dz / 4) ** 2
    nsteps = 400
    for _ in range(nsteps):
        col.step(dt, fd.FTCS)
    gn = g**nsteps
    assert np.max(np.abs(col.p[0] - gn * v)) / gn <= 1e-10


# --------------------------------------------------------------------------- CN order
def test_crank_nicolson_second_order_in_dzeta():
    """Crank-Nicolson (THETA, theta = 0.5) on the cosine mode, impermeable base.

    Exact: p = exp(-pi^2 c_v t / (4 h^2)) cos(pi zeta / 2). Fixed T = c_v t / h^2 = 0.5,
    dt proportional to dzeta^2 (r = 1, so the O(dt^2) time error is O(dzeta^4)),
    nz = 11, 21, 41, 81; error = max_k |p - exact|. Tolerance: observed order between
    successive grids > 1.8.
    """
    h, c_v, T = 1.0, 1.0e-2, 0.5
    errs = []
    for nz in (11, 21, 41, 81):
        col = Column(nz, h, c_v)
        fd.init_profile(np.ones(1), nz, col.p)
        col.advance(T * h * h / c_v, r_to_dt(1.0, h, c_v, nz), fd.THETA, 0.5)
        z = np.linspace(0.0, 1.0, nz)
        exact = np.exp(-(np.pi**2) * T / 4) * np.cos(np.pi * z / 2)
        errs.append(np.max(np.abs(col.p[0] - exact)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.8), (errs, orders)


# --------------------------------------------------------------------------- quarter cosine
@pytest.mark.parametrize("scheme", [fd.AUTO, fd.FTCS, fd.THETA], ids=["auto", "FTCS", "CN"])
def test_cosine_start_matches_quarter_cosine_model(scheme):
    """Cosine start p = pb cos(pi zeta/2), impermeable base, no source.

    Quarter-cosine model (eq. 4.55-4.64): p_b(t) = pb exp(-beta t), beta = pi^2 c_v/(4 h^2).
    Tolerance: |p_FD[0] / p_b - 1| <= 1 % at every step up to beta t = 3 (three e-folds).
    c_v = 1e-3 m2/s, h = 0.5 m, nz = 41, dt = 0.1 s (r = 0.64: AUTO picks Crank-Nicolson;
    FTCS is run at dt = 0.05 s, inside its bound).
    """
    nz, h, c_v, pb = 41, 0.5, 1.0e-3, 8.0e3
    beta = np.pi**2 * c_v / (4 * h * h)
    dt = 0.05 if scheme == fd.FTCS else 0.1
    col = Column(nz, h, c_v)
    fd.init_profile(np.array([pb]), nz, col.p)
    nsteps = int(np.ceil(3.0 / (beta * dt)))
    worst = 0.0
    for n in range(1, nsteps + 1):
        col.step(dt, scheme, 0.5)
        worst = max(worst, abs(col.p[0, 0] / (pb * np.exp(-beta * n * dt)) - 1.0))
    assert beta * nsteps * dt >= 3.0
    assert worst <= 0.01, worst


# --------------------------------------------------------------------------- sources
@pytest.mark.parametrize("scheme", [fd.FTCS, fd.THETA, fd.AUTO])
def test_height_change_source_exact(scheme):
    """c_v = 0, h grows linearly from 1 m to 3 m in 100 steps, p starts at 0.

    Closed form: p(zeta) = rho'g (h1 - h0)(1 - zeta), independent of the stepping.
    Tolerance: 1e-12 of rho'g (h1 - h0).
    """
    nz, rho_prime_g = 41, 1.05e4
    col = Column(nz, 1.0, 0.0, rho_prime_g=rho_prime_g)
    for h_new in np.linspace(1.0, 3.0, 101)[1:]:
        col.step(0.01, scheme, 0.5, h_new=h_new)
    z = np.linspace(0.0, 1.0, nz)
    exact = rho_prime_g * 2.0 * (1.0 - z)
    assert np.max(np.abs(col.p[0] - exact)) <= 1e-12 * rho_prime_g * 2.0


def test_porosity_source_exact():
    """c_v = 0, porosity falls from 0.4 to 0.3 in 50 steps (compaction), p starts at 0.

    Closed form: integral of -E_m/(1-n) dn = E_m ln((1 - n1)/(1 - n0)) at every point below
    the surface (p = 0 there). Tolerance: 1e-12 relative.
    """
    nz, E_m = 21, 2.0e6
    col = Column(nz, 1.0, 0.0, E_m=E_m, n=0.4)
    for n_new in np.linspace(0.4, 0.3, 51)[1:]:
        col.step(0.01, fd.AUTO, n_new=n_new)
    exact = E_m * np.log(0.7 / 0.6)
    assert np.max(np.abs(col.p[0, :-1] - exact)) <= 1e-12 * exact
    assert col.p[0, -1] == 0.0


# --------------------------------------------------------------------------- drained rack
def test_drained_base_relaxes_to_linear_profile():
    """Liquefied column p = rho'g h cos(pi zeta/2) over a drained base (eq. 5.2), c_v = 1 m2/s.

    Closed form: the steady state is p(zeta) = -rho_w g h (1 - zeta), the linear profile
    between the basal value -rho_w g h and 0 at the surface; it is an exact fixed point of
    every scheme (the discrete Laplacian of a linear profile is 0).
    Tolerances: fixed point to 1e-12 relative for FTCS/CN/implicit Euler; the relaxed column
    (AUTO, dt = 0.1 s, r = 160 -> implicit Euler, 60 steps) within 1e-6 relative of
    rho_w g h; never below -rho_w g h - 1e-6 p0 on the way.
    """
    nz, h, c_v, rho_w_g, rho_prime_g = 41, 1.0, 1.0, 9810.0, 1.0e4
    z = np.linspace(0.0, 1.0, nz)
    steady = -rho_w_g * h * (1.0 - z)
    for scheme, theta, dt in ((fd.FTCS, 0.0, 1e-4), (fd.THETA, 0.5, 0.1), (fd.THETA, 1.0, 0.1)):
        col = Column(nz, h, c_v, drained=True, rho_w_g=rho_w_g)
        col.p[0] = steady
        col.step(dt, scheme, theta)
        assert np.max(np.abs(col.p[0] - steady)) <= 1e-12 * rho_w_g * h

    col = Column(nz, h, c_v, drained=True, rho_w_g=rho_w_g)
    p0 = rho_prime_g * h
    fd.init_profile(np.array([p0]), nz, col.p)
    lowest = np.inf
    for _ in range(60):
        col.step(0.1, fd.AUTO)
        lowest = min(lowest, col.p.min())
    assert np.max(np.abs(col.p[0] - steady)) <= 1e-6 * rho_w_g * h
    assert lowest >= -rho_w_g * h - 1e-6 * p0
