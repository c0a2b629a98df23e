"""Basal friction laws: the Numba kernels (thesis chapter 2).

Every law shares one signature::

    tau(hn, speed, pb, cos_theta, params) -> float   # basal shear stress magnitude, Pa

* ``hn``         normal flow depth of the column (m), > 0
* ``speed``      depth-averaged speed along the bed (m/s), >= 0
* ``pb``         excess basal pore pressure (Pa)
* ``cos_theta``  normal-gravity ratio ``g_n / g``: cos(theta) of the local slope, plus the
                 centripetal term ``v^2 / (g r_c)`` where the path curves (section 2.3.6)
* ``params``     float64 array: ``params[0] = rho`` (density of the column, kg/m3),
                 ``params[1] = rho_b`` (density carried by the grain contacts: ``rho - rho_w``
                 when saturated, ``rho`` when dry), ``params[2] = g`` (m/s2), ``params[3:]``
                 the law's own parameters in the order of its ``Params`` model.

The direction is always ``-v/|v|``; the solver applies it and never lets friction reverse a
node's velocity within a step. The laws, their parameter models and ids are the table
``engine.law_params.RHEOLOGY``; ``LAWS`` is that table with each law's kernel bound, and
``law_id`` selects the branch of the Numba dispatcher ``basal_tau``; ``yield_stress`` is the stress a law holds
at zero speed (the static friction of ``holds_at_rest`` laws, 0 for the others).

Laws (id: name, eq.): 0 frictional 2.101-2.102, 1 voellmy 2.99, 2 newtonian 2.55,
3 bagnold 2.62, 4 bingham 2.66-2.71, 5 herschel_bulkley 2.91, 6 frictional_viscous 2.96-2.98,
7 manning 2.104, 8 perzyna 2.111, 9 perzyna_variant 2.112-2.114.

Each law's parameters are a pydantic model (in ``engine.law_params``, which does not import
Numba) whose fields document symbol, units, default, valid range and thesis equation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from engine.law_params import RHEOLOGY

# Index of the first law-specific parameter in the params array.
P0 = RHEOLOGY.first


# --------------------------------------------------------------------------- frictional


@njit(cache=True, nogil=True, fastmath=False)
def tau_frictional(hn, speed, pb, cos_theta, params):
    rho_b = params[1]
    g = params[2]
    tan_phi = params[P0]
    sigma = rho_b * g * hn * cos_theta - pb
    if sigma < 0.0:
        sigma = 0.0
    return sigma * tan_phi


# --------------------------------------------------------------------------- voellmy


@njit(cache=True, nogil=True, fastmath=False)
def tau_voellmy(hn, speed, pb, cos_theta, params):
    rho = params[0]
    g = params[2]
    xi = params[P0 + 1]
    return tau_frictional(hn, speed, pb, cos_theta, params) + rho * g * speed * speed / xi


@njit(cache=True, nogil=True, fastmath=False)
def _s_basal(hn, pb, cos_theta, params):
    """Basal frictional strength ``max(rho_b g h cos - p_b, 0) tan(phi)`` (eq. 2.97, 2.102)."""
    return tau_frictional(hn, 0.0, pb, cos_theta, params)


# --------------------------------------------------------------------------- newtonian


@njit(cache=True, nogil=True, fastmath=False)
def tau_newtonian(hn, speed, pb, cos_theta, params):
    return 3.0 * params[P0] * speed / hn


# --------------------------------------------------------------------------- bagnold


@njit(cache=True, nogil=True, fastmath=False)
def tau_bagnold(hn, speed, pb, cos_theta, params):
    r = speed / hn
    return 6.25 * params[P0] * params[P0 + 1] * r * r  # 25/4 mu_B sin(phi_B) (vbar/h)^2


# --------------------------------------------------------------------------- bingham
# Economized quadratic P2(eta) = 3/2 eta^2 - (57/16 + a) eta + 65/32 (eq. 2.69) against the
# exact cubic P3(eta) = (1 - eta)^2 (2 + eta) - a eta = 0 (eq. 2.68 with tau_B = tau_y / eta).
# Measured over a in [0, 1e8] (tests/unit/test_rheology_contract.py asserts these bounds):
# max relative error of tau_B 5.17 % (of eta 4.91 %), at a = 0, i.e. at rest the economized law
# holds tau_y / 0.9509 = 1.052 tau_y instead of tau_y; 3.4 % at a = 1e-3, 0.46 % at a = 1,
# 1.2 % at a = 10, tending to 1.54 % (tau_B -> 0.985 * 3 mu vbar / h) as a -> infinity.
BINGHAM_ECON_MAX_REL_ERR = 0.0517  # of tau_B, at a = 0


@njit(cache=True, nogil=True, fastmath=False)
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


@njit(cache=True, nogil=True, fastmath=False)
def tau_bingham(hn, speed, pb, cos_theta, params):
    tau_y = params[P0]
    a = 6.0 * params[P0 + 1] * speed / (tau_y * hn)
    return tau_y / bingham_eta(a, params[P0 + 2] != 0.0)


# --------------------------------------------------------------------------- herschel-bulkley


@njit(cache=True, nogil=True, fastmath=False)
def _log1pexp(u):
    if u > 30.0:
        return u + math.log1p(math.exp(-u))
    return math.log1p(math.exp(u))


@njit(cache=True, nogil=True, fastmath=False)
def _hb_residual(u, q, log_a):
    """log f(y) - log A with y = e^u, f = y^(q+1) ((q+1) y + q + 2) / (1 + y)^2; and d/du."""
    y = math.exp(u)
    lin = (q + 1.0) * y + q + 2.0
    g = (q + 1.0) * u + math.log(lin) - 2.0 * _log1pexp(u) - log_a
    dg = (q + 1.0) + (q + 1.0) * y / lin - 2.0 / (1.0 + math.exp(-u))
    return g, dg


@njit(cache=True, nogil=True, fastmath=False)
def tau_herschel_bulkley(hn, speed, pb, cos_theta, params):
    tau_y = params[P0]
    K = params[P0 + 1]
    q = 1.0 / params[P0 + 2]
    if speed <= 0.0:
        return tau_y
    # with tau_B = tau_y (1 + y): f(y) = A, A = vbar (q+1)(q+2) K^q / (h tau_y^q); f increases
    log_a = math.log(speed * (q + 1.0) * (q + 2.0) / hn) + q * (math.log(K) - math.log(tau_y))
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


@njit(cache=True, nogil=True, fastmath=False)
def tau_frictional_viscous(hn, speed, pb, cos_theta, params):
    m = params[P0 + 2]
    return _s_basal(hn, pb, cos_theta, params) + params[P0 + 1] * (
        (1.0 + 2.0 * m) / m * speed / hn) ** m


# --------------------------------------------------------------------------- manning


@njit(cache=True, nogil=True, fastmath=False)
def tau_manning(hn, speed, pb, cos_theta, params):
    n = params[P0]
    return params[0] * params[2] * n * n * speed * speed / hn ** (1.0 / 3.0)


# --------------------------------------------------------------------------- perzyna


@njit(cache=True, nogil=True, fastmath=False)
def tau_perzyna(hn, speed, pb, cos_theta, params):
    s_B = _s_basal(hn, pb, cos_theta, params)
    return s_B * (1.0 + (2.0 * params[P0 + 1] * speed / hn) ** (1.0 / params[P0 + 2]))


@njit(cache=True, nogil=True, fastmath=False)
def tau_perzyna_variant(hn, speed, pb, cos_theta, params):
    s_B = _s_basal(hn, pb, cos_theta, params)
    big_n = params[P0 + 2]
    n1 = params[P0 + 3]
    visc = (2.0 * params[P0 + 1] * speed / hn) ** (1.0 / big_n)
    return s_B + visc * params[P0 + 4] ** (n1 / big_n) * s_B ** ((big_n - n1) / big_n)


# --------------------------------------------------------------------------- registry
LAWS = RHEOLOGY.bind({
    "frictional": tau_frictional,
    "voellmy": tau_voellmy,
    "newtonian": tau_newtonian,
    "bagnold": tau_bagnold,
    "bingham": tau_bingham,
    "herschel_bulkley": tau_herschel_bulkley,
    "frictional_viscous": tau_frictional_viscous,
    "manning": tau_manning,
    "perzyna": tau_perzyna,
    "perzyna_variant": tau_perzyna_variant,
})
_ID = RHEOLOGY.ids
FRICTIONAL = _ID["frictional"]
VOELLMY = _ID["voellmy"]
NEWTONIAN = _ID["newtonian"]
BAGNOLD = _ID["bagnold"]
BINGHAM = _ID["bingham"]
HERSCHEL_BULKLEY = _ID["herschel_bulkley"]
FRICTIONAL_VISCOUS = _ID["frictional_viscous"]
MANNING = _ID["manning"]
PERZYNA = _ID["perzyna"]
PERZYNA_VARIANT = _ID["perzyna_variant"]


@njit(cache=True, nogil=True)
def basal_tau(law_id, hn, speed, pb, cos_theta, params):
    """Dispatch by ``law_id`` (the ids of ``engine.law_params.RHEOLOGY``)."""
    if law_id == FRICTIONAL:
        return tau_frictional(hn, speed, pb, cos_theta, params)
    elif law_id == VOELLMY:
        return tau_voellmy(hn, speed, pb, cos_theta, params)
    elif law_id == NEWTONIAN:
        return tau_newtonian(hn, speed, pb, cos_theta, params)
    elif law_id == BAGNOLD:
        return tau_bagnold(hn, speed, pb, cos_theta, params)
    elif law_id == BINGHAM:
        return tau_bingham(hn, speed, pb, cos_theta, params)
    elif law_id == HERSCHEL_BULKLEY:
        return tau_herschel_bulkley(hn, speed, pb, cos_theta, params)
    elif law_id == FRICTIONAL_VISCOUS:
        return tau_frictional_viscous(hn, speed, pb, cos_theta, params)
    elif law_id == MANNING:
        return tau_manning(hn, speed, pb, cos_theta, params)
    elif law_id == PERZYNA:
        return tau_perzyna(hn, speed, pb, cos_theta, params)
    elif law_id == PERZYNA_VARIANT:
        return tau_perzyna_variant(hn, speed, pb, cos_theta, params)
    return np.nan


@njit(cache=True, nogil=True)
def yield_stress(law_id, hn, pb, cos_theta, params):
    """Stress the law holds at zero speed (Pa): what the friction the solver applies
    (``basal_tau`` at the node's speed, never reversing it within a step) amounts to once a
    node has stopped; the law contract test checks it. 0 for the laws with ``holds_at_rest`` false; for the economized Bingham law it
    is ``tau_y / 0.9509`` (the quadratic's root at a = 0), so that starting and stopping agree."""
    return basal_tau(law_id, hn, 0.0, pb, cos_theta, params)
