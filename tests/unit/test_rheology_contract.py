"""One contract over every basal law in ``engine.rheology.LAWS``.

Each law: zero stress at rest unless it ``holds_at_rest``; never negative; never accelerates
(non-decreasing in speed); finite down to h = 1e-3 m and at speed 0; and its steady uniform
flow on an infinite slope (rho g h sin(theta) = tau(u*), found by bisection on the law itself)
matches the closed form within 1e-3.
"""

from __future__ import annotations

import math
import typing

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import TypeAdapter

from engine import rheology as R
from engine.law_params import RHEOLOGY

G = 9.81

# sensible parameters of every law (a new law without an entry here fails test_every_law_has_case)
CASES: dict[str, dict] = {
    "frictional": {"phi_deg": 30.0},
    "voellmy": {"mu": 0.2, "xi": 500.0},
    "newtonian": {"mu": 50.0},
    "bagnold": {"mu_B": 1000.0, "phi_deg": 30.0},
    "bingham": {"tau_y": 1000.0, "mu": 100.0, "exact": True},
    "herschel_bulkley": {"tau_y": 500.0, "K": 500.0, "m": 0.5},
    "frictional_viscous": {"phi_deg": 20.0, "mu_F": 50.0},
    "manning": {"n": 0.05},
    "perzyna": {"phi_deg": 20.0, "mu_PZ": 0.5, "N": 1.0},
    "perzyna_variant": {"phi_deg": 20.0, "mu_PZ": 0.5, "N": 2.0, "n1": 1.0},
}
NAMES = sorted(R.LAWS)


def packed(name: str, rho: float = 2000.0, rho_b: float | None = None, **over) -> np.ndarray:
    p = RHEOLOGY.parse({"law": name, **CASES[name], **over}, "test")
    return RHEOLOGY.pack(p, rho, rho if rho_b is None else rho_b, G)


def tau(name: str, h, speed, p_b, cos_theta, params) -> float:
    return R.basal_tau(R.LAWS[name].law_id, h, speed, p_b, cos_theta, params)


# --------------------------------------------------------------------------- registry
def test_every_law_has_case():
    assert set(CASES) == set(R.LAWS)


def test_registry_ids_unique_and_dispatch_matches_func():
    ids = sorted(law.law_id for law in R.LAWS.values())
    assert ids == list(range(len(R.LAWS)))
    assert R.LAWS["frictional"].law_id == 0 and R.LAWS["voellmy"].law_id == 1
    for name, law in R.LAWS.items():
        assert law.name == name
        assert set(law.phases) <= {"mixture", "solid", "fluid"} and law.phases
        prm = packed(name)
        for s in (0.0, 0.3, 7.0):
            assert tau(name, 0.8, s, 100.0, 0.9, prm) == law.func(0.8, s, 100.0, 0.9, prm)


@pytest.mark.parametrize("name", NAMES)
def test_params_documented_and_strict(name):
    model = R.LAWS[name].params
    assert model.model_config.get("extra") == "forbid"
    for fname, f in model.model_fields.items():
        if fname == "law":
            continue
        assert f.description and "eq." in f.description, (name, fname)
    with pytest.raises(ValueError):
        RHEOLOGY.parse({"law": name, **CASES[name], "not_a_param": 1.0}, "model.rheology")


def test_parse_unknown_law_names_field_and_known_laws():
    with pytest.raises(ValueError) as e:
        RHEOLOGY.parse({"law": "nope"}, "model.fluid_rheology")
    msg = str(e.value)
    assert "model.fluid_rheology" in msg and "nope" in msg
    assert all(n in msg for n in R.LAWS)
    with pytest.raises(ValueError, match="model.rheology"):
        RHEOLOGY.parse({"phi_deg": 30.0}, "model.rheology")
    with pytest.raises(ValueError, match="model.rheology"):
        RHEOLOGY.parse({"law": "newtonian", "mu": -1.0}, "model.rheology")


def test_rheology_union_discriminates():
    ta = TypeAdapter(RHEOLOGY.union())
    for name in NAMES:
        obj = ta.validate_python({"law": name, **CASES[name]})
        assert type(obj) is R.LAWS[name].params
    with pytest.raises(ValueError):
        ta.validate_python({"law": "nope"})
    assert typing.get_origin(RHEOLOGY.union()) is typing.Annotated


# --------------------------------------------------------------------------- at rest
@pytest.mark.parametrize("name", NAMES)
def test_rest_stress(name):
    law = R.LAWS[name]
    prm = packed(name)
    t0 = tau(name, 1.0, 0.0, 0.0, 1.0, prm)
    ys = R.yield_stress(law.law_id, 1.0, 0.0, 1.0, prm)
    assert ys == t0
    if law.holds_at_rest:
        assert t0 > 0.0
    else:
        assert t0 == 0.0
        assert tau(name, 0.01, 0.0, -1.0e4, 1.5, prm) == 0.0


# --------------------------------------------------------------------------- properties
hs = st.floats(1.0e-3, 20.0)
speeds = st.floats(0.0, 50.0)
pbs = st.floats(-1.0e4, 1.0e5)
coss = st.floats(0.1, 1.5)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=150, deadline=None)
@given(h=hs, s1=speeds, s2=speeds, p_b=pbs, c=coss)
def test_non_negative_finite_never_accelerates(name, h, s1, s2, p_b, c):
    prm = packed(name, rho_b=1000.0)  # saturated: rho' = rho - rho_w
    lo, hi = min(s1, s2), max(s1, s2)
    t_lo = tau(name, h, lo, p_b, c, prm)
    t_hi = tau(name, h, hi, p_b, c, prm)
    assert math.isfinite(t_lo) and math.isfinite(t_hi)
    assert t_lo >= 0.0 and t_hi >= 0.0
    assert t_hi >= t_lo * (1.0 - 1.0e-12)


@pytest.mark.parametrize("name", NAMES)
def test_finite_at_edges(name):
    prm = packed(name, rho_b=1000.0)
    for h in (1.0e-3, 20.0):
        for s in (0.0, 1.0e-12, 50.0):
            for p_b in (-1.0e4, 0.0, 1.0e5):
                for c in (0.1, 1.5):
                    t = tau(name, h, s, p_b, c, prm)
                    assert math.isfinite(t) and t >= 0.0, (h, s, p_b, c, t)


# --------------------------------------------------------------------------- steady slope
def steady(name, theta_deg, h, rho=2000.0, **over):
    th = math.radians(theta_deg)
    prm = packed(name, rho=rho, **over)
    target = rho * G * h * math.sin(th)
    f = lambda u: tau(name, h, u, 0.0, math.cos(th), prm) - target  # noqa: E731
    assert f(0.0) < 0.0, "the mass must start moving"
    lo, hi = 0.0, 1.0
    while f(hi) < 0.0:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) < 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1.0e-13 * hi:
            break
    return 0.5 * (lo + hi)


def _closed(name):
    """(theta_deg, h, closed-form steady speed, published value or None) of each law's case."""
    c = CASES[name]
    rho = 2000.0
    s, co = math.sin, math.cos
    if name == "newtonian":
        th, h = math.radians(10.0), 0.1
        return 10.0, h, rho * G * h * h * s(th) / (3.0 * c["mu"]), 0.2271
    if name == "voellmy":
        th, h = math.radians(30.0), 1.0
        return 30.0, h, math.sqrt(c["xi"] * h * (s(th) - c["mu"] * co(th))), 12.78
    if name == "bagnold":
        th, h = math.radians(10.0), 1.0
        sphi = math.sin(math.radians(c["phi_deg"]))
        return 10.0, h, 0.4 * h**1.5 * math.sqrt(rho * G * s(th) / (c["mu_B"] * sphi)), None
    if name == "bingham":
        th, h = math.radians(10.0), 1.0
        tb = rho * G * h * s(th)
        xi = c["tau_y"] / tb
        return 10.0, h, tb * h / (3.0 * c["mu"]) * (1 - 1.5 * xi + 0.5 * xi**3), 6.500
    if name == "herschel_bulkley":
        th, h = math.radians(10.0), 1.0
        tb = rho * G * h * s(th)
        eta, q = c["tau_y"] / tb, 1.0 / c["m"]
        u = h * (tb / c["K"]) ** q * (1 - eta) ** (q + 1) * (q + 1 + eta) / ((q + 1) * (q + 2))
        return 10.0, h, u, None
    th, h = math.radians(30.0), 1.0
    tb = rho * G * h * s(th)
    if name == "manning":
        return 30.0, h, h ** (2.0 / 3.0) * math.sqrt(s(th)) / c["n"], None
    sb = rho * G * h * co(th) * math.tan(math.radians(c["phi_deg"]))
    if name == "frictional_viscous":
        m = 2.0
        return 30.0, h, h * m / (1 + 2 * m) * ((tb - sb) / c["mu_F"]) ** (1 / m), None
    if name == "perzyna":
        return 30.0, h, h / (2 * c["mu_PZ"]) * (tb / sb - 1.0) ** c["N"], None
    if name == "perzyna_variant":
        n, n1 = c["N"], c["n1"]
        x = (tb - sb) / (101325.0 ** (n1 / n) * sb ** ((n - n1) / n))
        return 30.0, h, h / (2 * c["mu_PZ"]) * x**n, None
    return None


@pytest.mark.parametrize("name", NAMES)
def test_steady_uniform_flow(name):
    cf = _closed(name)
    if cf is None:
        assert name == "frictional"  # pure Coulomb: no steady speed, tau does not depend on it
        prm = packed(name)
        assert tau(name, 1.0, 0.0, 0.0, 0.9, prm) == tau(name, 1.0, 30.0, 0.0, 0.9, prm)
        return
    theta, h, u_closed, published = cf
    u = steady(name, theta, h)
    assert u == pytest.approx(u_closed, rel=1.0e-3)
    if published is not None:
        digits = len(f"{published}".split(".")[1])
        assert round(u, digits) == published


def test_steady_bingham_economized():
    # with the quadratic, the steady a follows from P2(eta) = 0 at eta = tau_y / tau_B
    tb = 2000.0 * G * math.sin(math.radians(10.0))
    eta = 1000.0 / tb
    a = (1.5 * eta**2 - 57.0 / 16.0 * eta + 65.0 / 32.0) / eta
    u = steady("bingham", 10.0, 1.0, exact=False)
    assert u == pytest.approx(a * 1000.0 * 1.0 / (6.0 * 100.0), rel=1.0e-3)
    assert u == pytest.approx(6.500, rel=0.06)  # within the economization error


def test_herschel_bulkley_m1_is_bingham_exact():
    hb = packed("herschel_bulkley", tau_y=1000.0, K=100.0, m=1.0)
    bi = packed("bingham")
    for h in (1.0e-3, 0.1, 1.0, 20.0):
        for s in (0.0, 1.0e-9, 1.0e-3, 0.5, 6.5, 50.0):
            assert tau("herschel_bulkley", h, s, 0.0, 1.0, hb) == pytest.approx(
                tau("bingham", h, s, 0.0, 1.0, bi), rel=1.0e-10)


def test_herschel_bulkley_no_yield_limit_is_eq_2_96():
    # tau_y -> 0: tau_B = K ((1+2m)/m vbar/h)^m (eq. 2.96 with s_B = 0)
    m, k, h, v = 0.5, 50.0, 0.7, 3.0
    prm = packed("herschel_bulkley", tau_y=1.0e-6, K=k, m=m)
    assert tau("herschel_bulkley", h, v, 0.0, 1.0, prm) == pytest.approx(
        k * ((1 + 2 * m) / m * v / h) ** m, rel=1.0e-6)


# --------------------------------------------------------------------------- economization
def test_bingham_economized_error_against_exact_cubic():
    """Economized P2 (eq. 2.69) against the exact cubic (eq. 2.68) for a in [0, 1e8]:
    max relative error of tau_B = tau_y/eta is 5.17 %, at a = 0 (eta 0.9509 instead of 1)."""
    a = np.concatenate([[0.0], np.logspace(-12, 8, 4001)])
    e_ec = np.array([R.bingham_eta(x, False) for x in a])
    e_ex = np.array([R.bingham_eta(x, True) for x in a])
    # the exact root solves the cubic to round-off and lies in (0, 1]
    assert np.all((e_ex > 0) & (e_ex <= 1)) and np.all((e_ec > 0) & (e_ec <= 1))
    res = (1 - e_ex) ** 2 * (2 + e_ex) - a * e_ex
    assert np.max(np.abs(res) / (2 + a * e_ex)) < 1.0e-14
    err_tau = np.abs(e_ex / e_ec - 1.0)
    assert err_tau.max() == pytest.approx(0.05166, abs=1.0e-4)
    assert a[np.argmax(err_tau)] == 0.0
    assert err_tau.max() <= R.BINGHAM_ECON_MAX_REL_ERR
    assert err_tau[a > 1.0e4].max() < 0.0155  # Newtonian limit: 3 mu v / h * 64/65
    assert R.bingham_eta(0.0, False) == pytest.approx(0.9509, abs=1.0e-4)
