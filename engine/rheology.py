"""Basal friction laws (thesis chapter 2; MODEL.md section 3).

Every law shares one signature::

    tau(h, speed, p_b, cos_theta, params) -> float   # basal shear stress magnitude, Pa

* ``h``          normal flow depth of the column (m), > 0
* ``speed``      depth-averaged speed along the bed (m/s), >= 0
* ``p_b``        excess basal pore pressure (Pa)
* ``cos_theta``  normal-gravity ratio ``g_n / g``: cos(theta) of the local slope, plus the
                 centripetal term ``v^2 / (g r_c)`` where the path curves (section 2.3.6)
* ``params``     float64 array: ``params[0] = rho`` (density of the column, kg/m3),
                 ``params[1] = rho_b`` (density carried by the grain contacts: ``rho - rho_w``
                 when saturated, ``rho`` when dry), ``params[2] = g`` (m/s2), ``params[3:]``
                 the law's own parameters in the order of its ``Params`` model.

The direction is always ``-v/|v|``; the solver applies it and never lets friction reverse a
node's velocity within a step. Laws are looked up by name in ``LAWS``; ``law_id`` selects
the branch of the Numba dispatcher ``basal_tau``; ``yield_stress`` is the stress a law holds
at zero speed (the static friction of ``holds_at_rest`` laws, 0 for the others).

Laws (id: name, eq.): 0 frictional 2.101-2.102, 1 voellmy 2.99, 2 newtonian 2.55,
3 bagnold 2.62, 4 bingham 2.66-2.71, 5 herschel_bulkley 2.91, 6 frictional_viscous 2.96-2.98,
7 manning 2.104, 8 perzyna 2.111, 9 perzyna_variant 2.112-2.114.

Each law's parameters are a pydantic model whose fields document symbol, units, default,
valid range and thesis equation; the scenario schema and the API docs are generated from
them: ``law_params_union()`` is the discriminated union (on ``law``) for the scenario
schema and ``parse_law(d, field)`` validates one table, naming ``field`` in its errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union

import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

# Index of the first law-specific parameter in the params array.
P0 = 3


class LawParams(BaseModel):
    """Base of every law's parameter model; ``pack`` gives the float array after P0."""

    model_config = ConfigDict(extra="forbid")

    def pack(self) -> list[float]:  # pragma: no cover - overridden
        raise NotImplementedError


# --------------------------------------------------------------------------- frictional
class FrictionalParams(LawParams):
    """Coulomb friction with basal pore pressure, thesis eq. 2.101-2.102."""

    law: Literal["frictional"] = "frictional"
    phi_deg: float | None = Field(
        None, ge=0.0, lt=90.0,
        description="phi_B: basal friction angle (deg), 0 <= phi < 90 (0: frictionless); eq. 2.101. Give phi_deg or mu.",
    )
    mu: float | None = Field(
        None, ge=0.0, lt=10.0, description="tan(phi_B): basal friction coefficient (-), >= 0 (0: frictionless); eq. 2.101."
    )

    @model_validator(mode="after")
    def _one_of(self):
        if (self.phi_deg is None) == (self.mu is None):
            raise ValueError("give exactly one of phi_deg or mu")
        return self

    def tan_phi(self) -> float:
        return self.mu if self.mu is not None else math.tan(math.radians(self.phi_deg))

    def pack(self) -> list[float]:
        return [self.tan_phi()]


@njit(cache=True, fastmath=False)
def tau_frictional(h, speed, p_b, cos_theta, params):
    rho_b = params[1]
    g = params[2]
    tan_phi = params[P0]
    sigma = rho_b * g * h * cos_theta - p_b
    if sigma < 0.0:
        sigma = 0.0
    return sigma * tan_phi


# --------------------------------------------------------------------------- voellmy
class VoellmyParams(FrictionalParams):
    """Voellmy: Coulomb with pore pressure plus turbulent drag rho g v^2 / xi, eq. 2.99."""

    law: Literal["voellmy"] = "voellmy"  # type: ignore[assignment]
    xi: float = Field(
        500.0, gt=0.0, le=1.0e6,
        description="xi: turbulence coefficient (m/s2), 0 < xi <= 1e6, default 500; eq. 2.99.",
    )

    def pack(self) -> list[float]:
        return [self.tan_phi(), self.xi]


@njit(cache=True, fastmath=False)
def tau_voellmy(h, speed, p_b, cos_theta, params):
    rho = params[0]
    g = params[2]
    xi = params[P0 + 1]
    return tau_frictional(h, speed, p_b, cos_theta, params) + rho * g * speed * speed / xi


@njit(cache=True, fastmath=False)
def _s_basal(h, p_b, cos_theta, params):
    """Basal frictional strength ``max(rho_b g h cos - p_b, 0) tan(phi)`` (eq. 2.97, 2.102)."""
    return tau_frictional(h, 0.0, p_b, cos_theta, params)


# --------------------------------------------------------------------------- newtonian
class NewtonianParams(LawParams):
    """Newtonian laminar sheet, parabolic profile: ``tau_B = 3 mu vbar / h``, eq. 2.55."""

    law: Literal["newtonian"] = "newtonian"
    mu: float = Field(
        ..., gt=0.0, le=1.0e7,
        description="mu: dynamic viscosity (Pa s), 0 < mu <= 1e7, no default; eq. 2.55.",
    )

    def pack(self) -> list[float]:
        return [self.mu]


@njit(cache=True, fastmath=False)
def tau_newtonian(h, speed, p_b, cos_theta, params):
    return 3.0 * params[P0] * speed / h


# --------------------------------------------------------------------------- bagnold
class BagnoldParams(LawParams):
    """Bagnold dilatant granular fluid, ``tau = mu_B sin(phi_B) (dv/dz)^2`` (eq. 2.57), giving
    ``tau_B = 25/4 mu_B sin(phi_B) vbar^2 / h^2``, eq. 2.62 (steady
    ``vbar = 2/5 h^1.5 sqrt(rho g sin(theta) / (mu_B sin(phi_B)))``, eq. 2.61)."""

    law: Literal["bagnold"] = "bagnold"
    mu_B: float = Field(
        ..., gt=0.0, le=1.0e7,
        description="mu_B: Bagnold material constant (Pa s2 = kg/m), 0 < mu_B <= 1e7, no default; eq. 2.57, 2.62.",
    )
    phi_deg: float = Field(
        ..., gt=0.0, lt=90.0,
        description="phi_B: angle of the Bagnold stress path (deg), 0 < phi_B < 90, no default; eq. 2.57, 2.62.",
    )

    def pack(self) -> list[float]:
        return [self.mu_B, math.sin(math.radians(self.phi_deg))]


@njit(cache=True, fastmath=False)
def tau_bagnold(h, speed, p_b, cos_theta, params):
    r = speed / h
    return 6.25 * params[P0] * params[P0 + 1] * r * r  # 25/4 mu_B sin(phi_B) (vbar/h)^2


# --------------------------------------------------------------------------- bingham
# Economized quadratic P2(eta) = 3/2 eta^2 - (57/16 + a) eta + 65/32 (eq. 2.69) against the
# exact cubic P3(eta) = (1 - eta)^2 (2 + eta) - a eta = 0 (eq. 2.68 with tau_B = tau_y / eta).
# Measured over a in [0, 1e8] (tests/unit/test_rheology_contract.py asserts these bounds):
# max relative error of tau_B 5.17 % (of eta 4.91 %), at a = 0, i.e. at rest the economized law
# holds tau_y / 0.9509 = 1.052 tau_y instead of tau_y; 3.4 % at a = 1e-3, 0.46 % at a = 1,
# 1.2 % at a = 10, tending to 1.54 % (tau_B -> 0.985 * 3 mu vbar / h) as a -> infinity.
BINGHAM_ECON_MAX_REL_ERR = 0.0517  # of tau_B, at a = 0


class BinghamParams(LawParams):
    """Bingham viscoplastic sheet ``tau = tau_y + mu dv/dz`` (eq. 2.63): ``tau_B = tau_y / eta``
    (eq. 2.71), eta = h_p / h = tau_y / tau_B the relative plug height (eq. 2.66), root in (0, 1]
    of the economized quadratic of eq. 2.69 with ``a = 6 mu vbar / (tau_y h)`` (eq. 2.70), or with
    ``exact`` of the cubic ``vbar = tau_B h / (6 mu) (1 - eta)^2 (2 + eta)`` (eq. 2.68)."""

    law: Literal["bingham"] = "bingham"
    tau_y: float = Field(
        ..., gt=0.0, le=1.0e7,
        description="tau_y: yield stress (Pa), 0 < tau_y <= 1e7, no default; eq. 2.63, 2.66.",
    )
    mu: float = Field(
        ..., gt=0.0, le=1.0e7,
        description="mu: Bingham viscosity (Pa s), 0 < mu <= 1e7, no default; eq. 2.63, 2.70.",
    )
    exact: bool = Field(
        False,
        description="exact: solve the exact cubic of eq. 2.68 (Newton) instead of the economized "
        "quadratic of eq. 2.69 (tau_B off by up to 5.2 %); default false.",
    )

    def pack(self) -> list[float]:
        return [self.tau_y, self.mu, 1.0 if self.exact else 0.0]


@njit(cache=True, fastmath=False)
def bingham_eta(a, exact):
    """Relative plug height eta in (0, 1] for ``a = 6 mu vbar / (tau_y h) >= 0``."""
    if a < 0.0:
        a = 0.0
    if not exact:
        # smaller root of P2 in its cancellation-free form 2c / (b + sqrt(b^2 - 4 A c))
        b = 57.0 / 16.0 + a
        return (65.0 / 16.0) / (b + b * math.sqrt(1.0 - (195.0 / 16.0) / (b * b)))
    if a == 0.0:
        return 1.0
    # P3 is convex and decreasing on [0, 1]: Newton from a point below the root climbs to it
    # monotonically. Both starts have P3 > 0: P3(2/(3+a)) = (2/(3+a))^3, and with
    # d = 1 - eta = sqrt(a/2) <= 1, P3 = d^2 (3 - d) - a (1 - d) >= 2 d^2 - a + a d = a d.
    eta = max(2.0 / (3.0 + a), 1.0 - math.sqrt(0.5 * a))
    for _ in range(200):
        d = 1.0 - eta
        f = d * d * (2.0 + eta) - a * eta
        fp = 3.0 * eta * eta - 3.0 - a
        new = eta - f / fp
        if new > 1.0:
            new = 1.0
        if abs(new - eta) <= 1.0e-15 * eta:
            return new
        eta = new
    return eta


@njit(cache=True, fastmath=False)
def tau_bingham(h, speed, p_b, cos_theta, params):
    tau_y = params[P0]
    a = 6.0 * params[P0 + 1] * speed / (tau_y * h)
    return tau_y / bingham_eta(a, params[P0 + 2] != 0.0)


# --------------------------------------------------------------------------- herschel-bulkley
class HerschelBulkleyParams(LawParams):
    """Herschel-Bulkley ``tau = tau_y + K (dv/dz)^m`` (eq. 2.91). Integrating the infinite-sheet
    profile (the thesis gives only the simple-shear law) with eta = tau_y / tau_B and q = 1/m:
    ``vbar = h (tau_B/K)^q (1 - eta)^(q+1) (q + 1 + eta) / ((q+1)(q+2))``; m = 1 is eq. 2.68,
    tau_y = 0 is eq. 2.96. tau_B is found from vbar by a safeguarded Newton iteration."""

    law: Literal["herschel_bulkley"] = "herschel_bulkley"
    tau_y: float = Field(
        ..., gt=0.0, le=1.0e7,
        description="tau_y: yield stress (Pa), 0 < tau_y <= 1e7, no default; eq. 2.91.",
    )
    K: float = Field(
        ..., gt=0.0, le=1.0e7,
        description="K: consistency (Pa s^m), 0 < K <= 1e7, no default; eq. 2.91.",
    )
    m: float = Field(
        1.0, ge=0.1, le=5.0,
        description="m: flow index (-), 0.1 <= m <= 5, default 1 (Bingham); eq. 2.91.",
    )

    def pack(self) -> list[float]:
        return [self.tau_y, self.K, self.m]


@njit(cache=True, fastmath=False)
def _log1pexp(u):
    if u > 30.0:
        return u + math.log1p(math.exp(-u))
    return math.log1p(math.exp(u))


@njit(cache=True, fastmath=False)
def _hb_residual(u, q, log_a):
    """log f(y) - log A with y = e^u, f = y^(q+1) ((q+1) y + q + 2) / (1 + y)^2; and d/du."""
    y = math.exp(u)
    lin = (q + 1.0) * y + q + 2.0
    g = (q + 1.0) * u + math.log(lin) - 2.0 * _log1pexp(u) - log_a
    dg = (q + 1.0) + (q + 1.0) * y / lin - 2.0 / (1.0 + math.exp(-u))
    return g, dg


@njit(cache=True, fastmath=False)
def tau_herschel_bulkley(h, speed, p_b, cos_theta, params):
    tau_y = params[P0]
    k = params[P0 + 1]
    q = 1.0 / params[P0 + 2]
    if speed <= 0.0:
        return tau_y
    # with tau_B = tau_y (1 + y): f(y) = A, A = vbar (q+1)(q+2) K^q / (h tau_y^q); f increases
    log_a = math.log(speed * (q + 1.0) * (q + 2.0) / h) + q * (math.log(k) - math.log(tau_y))
    # start from the small-y (y^(q+1) (q+2)) or large-y ((q+1) y^q) asymptote
    if log_a < math.log(q + 2.0):
        u = (log_a - math.log(q + 2.0)) / (q + 1.0)
    else:
        u = (log_a - math.log(q + 1.0)) / q
    lo = u - 1.0
    hi = u + 1.0
    while _hb_residual(lo, q, log_a)[0] > 0.0:
        lo -= 2.0 * (hi - lo)
    while _hb_residual(hi, q, log_a)[0] < 0.0:
        hi += 2.0 * (hi - lo)
    for _ in range(100):
        g, dg = _hb_residual(u, q, log_a)
        if g > 0.0:
            hi = u
        else:
            lo = u
        new = u - g / dg if dg > 0.0 else 0.5 * (lo + hi)
        if not (lo < new < hi):
            new = 0.5 * (lo + hi)
        if abs(new - u) <= 1.0e-14 * max(1.0, abs(u)):
            u = new
            break
        u = new
    return tau_y * (1.0 + math.exp(u))


# --------------------------------------------------------------------------- frictional-viscous
class FrictionalViscousParams(FrictionalParams):
    """Frictional fluid (Chen-Ling without cohesion), ``tau = s + mu_F (dv/dz)^m`` (eq. 2.92):
    ``tau_B = s_B + mu_F ((1+2m)/m)^m vbar^m / h^m`` (eq. 2.96), s_B the Coulomb strength with
    basal pore pressure (eq. 2.97); m = 2 (default) is eq. 2.98, ``s_B + 25/4 mu_F vbar^2/h^2``."""

    law: Literal["frictional_viscous"] = "frictional_viscous"  # type: ignore[assignment]
    mu_F: float = Field(
        ..., gt=0.0, le=1.0e7,
        description="mu_F: viscosity-like coefficient (Pa s^m; Pa s2 for m = 2), 0 < mu_F <= 1e7, no default; eq. 2.92, 2.96-2.98.",
    )
    m: float = Field(
        2.0, ge=0.1, le=5.0,
        description="m: rate exponent (-), 0.1 <= m <= 5, default 2 (eq. 2.98); eq. 2.96.",
    )

    def pack(self) -> list[float]:
        return [self.tan_phi(), self.mu_F, self.m]


@njit(cache=True, fastmath=False)
def tau_frictional_viscous(h, speed, p_b, cos_theta, params):
    m = params[P0 + 2]
    return _s_basal(h, p_b, cos_theta, params) + params[P0 + 1] * (
        (1.0 + 2.0 * m) / m * speed / h) ** m


# --------------------------------------------------------------------------- manning
class ManningParams(LawParams):
    """Chezy-Manning turbulent channel friction ``tau_B = rho g n^2 vbar^2 / h^(1/3)`` (eq. 2.104;
    the thesis prints ``rho g n^2 |v| v / h^(7/3)``, which is not a stress; this is the form of
    MODEL.md, which gives Manning's ``vbar = h^(2/3) sqrt(sin(theta)) / n`` on a steady slope)."""

    law: Literal["manning"] = "manning"
    n: float = Field(
        ..., gt=0.0, le=1.0,
        description="n_M: Manning roughness (s m^-1/3), 0 < n <= 1, no default (water 0.01-0.05, debris 0.05-0.2); eq. 2.104.",
    )

    def pack(self) -> list[float]:
        return [self.n]


@njit(cache=True, fastmath=False)
def tau_manning(h, speed, p_b, cos_theta, params):
    n = params[P0]
    return params[0] * params[2] * n * n * speed * speed / h ** (1.0 / 3.0)


# --------------------------------------------------------------------------- perzyna
class PerzynaParams(FrictionalParams):
    """Perzyna viscoplastic Mohr-Coulomb, ``dv/dz = (1/mu_PZ) ((tau - s)/s)^N`` (eq. 2.106) with
    the linear profile ``dv/dz = 2 vbar/h`` (eq. 2.110): ``tau_B = s_B [1 + (2 mu_PZ vbar/h)^(1/N)]``
    (eq. 2.111), s_B the Coulomb strength with basal pore pressure (eq. 2.97)."""

    law: Literal["perzyna"] = "perzyna"  # type: ignore[assignment]
    mu_PZ: float = Field(
        ..., gt=0.0, le=1.0e6,
        description="mu_PZ: inverse fluidity 1/gamma (s), 0 < mu_PZ <= 1e6, no default; eq. 2.106, 2.111.",
    )
    N: float = Field(
        1.0, ge=0.05, le=20.0,
        description="N: Perzyna exponent (-), 0.05 <= N <= 20, default 1; eq. 2.106, 2.111.",
    )

    def pack(self) -> list[float]:
        return [self.tan_phi(), self.mu_PZ, self.N]


@njit(cache=True, fastmath=False)
def tau_perzyna(h, speed, p_b, cos_theta, params):
    s = _s_basal(h, p_b, cos_theta, params)
    return s * (1.0 + (2.0 * params[P0 + 1] * speed / h) ** (1.0 / params[P0 + 2]))


class PerzynaVariantParams(PerzynaParams):
    """Pastor (2015) variant ``dv/dz = gamma (tau - s)^N / (p_atm^n1 s^n2)``, N = n1 + n2
    (eq. 2.112): ``tau_B = s_B [1 + (2 mu_PZ vbar/h)^(1/N) (p_atm / s_B)^(n1/N)]`` (eq. 2.114),
    evaluated as ``s_B + (2 mu_PZ vbar/h)^(1/N) p_atm^(n1/N) s_B^(n2/N)`` (finite at s_B = 0)."""

    law: Literal["perzyna_variant"] = "perzyna_variant"  # type: ignore[assignment]
    n1: float = Field(
        0.0, ge=0.0, le=20.0,
        description="n1: exponent on p_atm (-), 0 <= n1 <= N, default 0 (= perzyna); n2 = N - n1; eq. 2.112-2.114.",
    )
    p_atm: float = Field(
        101325.0, gt=0.0, le=1.0e8,
        description="p_atm: reference pressure (Pa), 0 < p_atm <= 1e8, default 101325; eq. 2.112, 2.114.",
    )

    @model_validator(mode="after")
    def _n1_le_n(self):
        if self.n1 > self.N:
            raise ValueError("n1 must not exceed N (n2 = N - n1 >= 0)")
        return self

    def pack(self) -> list[float]:
        return [self.tan_phi(), self.mu_PZ, self.N, self.n1, self.p_atm]


@njit(cache=True, fastmath=False)
def tau_perzyna_variant(h, speed, p_b, cos_theta, params):
    s = _s_basal(h, p_b, cos_theta, params)
    big_n = params[P0 + 2]
    n1 = params[P0 + 3]
    visc = (2.0 * params[P0 + 1] * speed / h) ** (1.0 / big_n)
    return s + visc * params[P0 + 4] ** (n1 / big_n) * s ** ((big_n - n1) / big_n)


# --------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class Law:
    """One entry of the registry."""

    law_id: int
    name: str
    func: object
    params: type[LawParams]
    holds_at_rest: bool  # yield-stress / frictional laws hold a mass at rest below yield
    phases: tuple[str, ...]  # which of "mixture", "solid", "fluid" it is valid for
    equation: str


LAWS: dict[str, Law] = {
    "frictional": Law(0, "frictional", tau_frictional, FrictionalParams, True,
                      ("mixture", "solid"), "2.101-2.102"),
    "voellmy": Law(1, "voellmy", tau_voellmy, VoellmyParams, True,
                   ("mixture", "solid"), "2.99"),
    "newtonian": Law(2, "newtonian", tau_newtonian, NewtonianParams, False,
                     ("mixture", "fluid"), "2.55"),
    "bagnold": Law(3, "bagnold", tau_bagnold, BagnoldParams, False,
                   ("mixture", "solid"), "2.57-2.62"),
    "bingham": Law(4, "bingham", tau_bingham, BinghamParams, True,
                   ("mixture",), "2.63-2.71"),
    "herschel_bulkley": Law(5, "herschel_bulkley", tau_herschel_bulkley, HerschelBulkleyParams,
                            True, ("mixture",), "2.91"),
    "frictional_viscous": Law(6, "frictional_viscous", tau_frictional_viscous,
                              FrictionalViscousParams, True, ("mixture", "solid"), "2.92-2.98"),
    "manning": Law(7, "manning", tau_manning, ManningParams, False,
                   ("mixture", "fluid"), "2.104"),
    "perzyna": Law(8, "perzyna", tau_perzyna, PerzynaParams, True,
                   ("mixture", "solid"), "2.105-2.111"),
    "perzyna_variant": Law(9, "perzyna_variant", tau_perzyna_variant, PerzynaVariantParams, True,
                           ("mixture", "solid"), "2.112-2.114"),
}


@njit(cache=True)
def basal_tau(law_id, h, speed, p_b, cos_theta, params):
    """Dispatch by ``law_id`` (the registry's ids)."""
    if law_id == 0:
        return tau_frictional(h, speed, p_b, cos_theta, params)
    elif law_id == 1:
        return tau_voellmy(h, speed, p_b, cos_theta, params)
    elif law_id == 2:
        return tau_newtonian(h, speed, p_b, cos_theta, params)
    elif law_id == 3:
        return tau_bagnold(h, speed, p_b, cos_theta, params)
    elif law_id == 4:
        return tau_bingham(h, speed, p_b, cos_theta, params)
    elif law_id == 5:
        return tau_herschel_bulkley(h, speed, p_b, cos_theta, params)
    elif law_id == 6:
        return tau_frictional_viscous(h, speed, p_b, cos_theta, params)
    elif law_id == 7:
        return tau_manning(h, speed, p_b, cos_theta, params)
    elif law_id == 8:
        return tau_perzyna(h, speed, p_b, cos_theta, params)
    elif law_id == 9:
        return tau_perzyna_variant(h, speed, p_b, cos_theta, params)
    return np.nan


@njit(cache=True)
def yield_stress(law_id, h, p_b, cos_theta, params):
    """Stress the law holds at zero speed (Pa): the static friction the solver uses to keep a
    node at rest. 0 for the laws with ``holds_at_rest`` false; for the economized Bingham law it
    is ``tau_y / 0.9509`` (the quadratic's root at a = 0), so that starting and stopping agree."""
    return basal_tau(law_id, h, 0.0, p_b, cos_theta, params)


def get_law(name: str) -> Law:
    try:
        return LAWS[name]
    except KeyError:
        raise KeyError(f"unknown law '{name}'; known: {', '.join(sorted(LAWS))}") from None


def pack_params(p: LawParams, rho: float, rho_b: float, g: float) -> np.ndarray:
    """The float64 params array of the common signature."""
    return np.array([rho, rho_b, g, *p.pack()], dtype=np.float64)


def params_union(models: list[type[BaseModel]]) -> Any:
    """Pydantic discriminated union (on ``law``) over ``models``."""
    return Annotated[Union[tuple(models)], Field(discriminator="law")]  # noqa: UP007


def law_params_union() -> Any:
    """Discriminated union over every basal law's Params, for the scenario schema."""
    return params_union([law.params for law in LAWS.values()])


def parse_entry(registry: dict, d: Any, field: str, kind: str = "law") -> BaseModel:
    """Validate ``{"law": name, **params}`` against ``registry``; ValueError names ``field``."""
    known = ", ".join(sorted(registry))
    if not isinstance(d, dict) or "law" not in d:
        raise ValueError(f"{field}: missing key 'law'; known {kind}s: {known}")
    name = d["law"]
    if name not in registry:
        raise ValueError(f"{field}: unknown {kind} '{name}'; known {kind}s: {known}")
    try:
        return registry[name].params.model_validate(d)
    except ValidationError as e:
        raise ValueError(f"{field}: invalid parameters for {kind} '{name}': {e}") from None


def parse_law(d: dict, field: str) -> LawParams:
    """Parse a basal law table (``{"law": "voellmy", "phi_deg": 30, ...}``) of scenario ``field``."""
    return parse_entry(LAWS, d, field, "law")  # type: ignore[return-value]
