"""Drag between phases (engine.interaction; docs/model.md section 5, eq. 3.170-3.176)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import TypeAdapter

from engine import interaction as I
from engine.law_params import DRAG, DarcyParams

RHO_S, RHO_W, G = 2650.0, 1000.0, 9.81
CASES = {
    "darcy": {"K": 1.0e-3},
    "anderson_jackson": {"V_T": 0.01, "m": 1.0},
    "kozeny_carman": {"K0": 1.0e-3},
}


def packed(name, **over):
    return DRAG.pack(DRAG.parse({"law": name, **CASES[name], **over}, "test"),
                         RHO_S, RHO_W, G)


def aj_coeff(n, v_t, m):
    return I.drag_coeff(1, n, packed("anderson_jackson", V_T=v_t, m=m))


def test_registry():
    assert set(CASES) == set(I.DRAG_LAWS)
    assert sorted(d.law_id for d in I.DRAG_LAWS.values()) == list(range(len(I.DRAG_LAWS)))
    for name, law in I.DRAG_LAWS.items():
        assert law.name == name
        assert law.params.model_config.get("extra") == "forbid"
        for fname, f in law.params.model_fields.items():
            assert fname == "law" or (f.description and "eq." in f.description)
        prm = packed(name)
        assert I.drag_coeff(law.law_id, 0.4, prm) == law.func(0.4, prm)


@pytest.mark.parametrize("name", sorted(CASES))
@settings(max_examples=100, deadline=None)
@given(n=st.floats(1.0e-3, 1.0 - 1.0e-3))
def test_coefficients_positive_finite(name, n):
    c = I.drag_coeff(I.DRAG_LAWS[name].law_id, n, packed(name))
    assert math.isfinite(c) and c > 0.0


def test_closed_forms():
    n = 0.3
    assert I.drag_coeff(0, n, packed("darcy")) == pytest.approx(n**2 * RHO_W * G / 1.0e-3, rel=1e-14)
    assert aj_coeff(n, 0.01, 2.0) == pytest.approx(
        n * (1 - n) / (0.01 * n**2) * (RHO_S - RHO_W) * G, rel=1e-14)
    assert I.drag_coeff(2, n, packed("kozeny_carman")) == pytest.approx(
        (1 - n**2) / n * RHO_W * G / 1.0e-3, rel=1e-14)
    assert I.drag_coeff(2, n, packed("kozeny_carman", form="classical")) == pytest.approx(
        (1 - n) ** 2 / n * RHO_W * G / 1.0e-3, rel=1e-14)


@pytest.mark.parametrize("m", [0.0, 1.0, 2.0, 3.5])
@pytest.mark.parametrize("v_t", [1.0e-6, 1.0e-4, 0.01, 0.75, 10.0])
@pytest.mark.parametrize("n", [0.05, 0.28, 0.5, 0.9])
def test_anderson_jackson_equals_darcy_with_equivalent_K(n, v_t, m):
    k = I.equivalent_K(n, v_t, m, RHO_S, RHO_W)
    assert k == pytest.approx(n ** (m + 1) * v_t * RHO_W / ((1 - n) * (RHO_S - RHO_W)), rel=1e-14)
    # the kernel directly (K above the schema's bound of 1 m/s where V_T is large)
    c_d = I.drag_coeff(0, n, np.array([RHO_S, RHO_W, G, k]))
    assert c_d == pytest.approx(aj_coeff(n, v_t, m), rel=1e-12)


def test_kozeny_carman_is_darcy_with_eq_3_176():
    for n in (0.1, 0.3, 0.6):
        k = 1.0e-3 * n**3 / (1 - n**2)
        c_d = I.drag_coeff(0, n, DRAG.pack(DarcyParams(K=k), RHO_S, RHO_W, G))
        assert I.drag_coeff(2, n, packed("kozeny_carman")) == pytest.approx(c_d, rel=1e-13)


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad", [{"V_T": 0.0}, {"V_T": -1.0e-3}, {"m": -1.0}, {"V_T": 1.0, "x": 1}])
def test_bad_params_raise(bad):
    with pytest.raises(ValueError, match="model.interaction"):
        DRAG.parse({"law": "anderson_jackson", "V_T": 0.01, **bad}, "model.interaction")


def test_bad_params_raise_in_kernel():
    prm = packed("anderson_jackson")
    prm[I.Q0] = 0.0  # V_T = 0 reaching the kernel directly
    with pytest.raises(ValueError):
        I.drag_coeff(1, 0.3, prm)
    with pytest.raises(ValueError):
        I.equivalent_K(0.3, -1.0, 1.0, RHO_S, RHO_W)


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("n", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_porosity_outside_unit_interval_raises(name, n):
    with pytest.raises(ValueError):
        I.drag_coeff(I.DRAG_LAWS[name].law_id, n, packed(name))
    with pytest.raises(ValueError):
        I.equivalent_K(n, 0.01, 1.0, RHO_S, RHO_W)


def test_parse_unknown_drag_law():
    with pytest.raises(ValueError) as e:
        DRAG.parse({"law": "stokes"}, "model.interaction")
    assert "model.interaction" in str(e.value)
    assert all(name in str(e.value) for name in I.DRAG_LAWS)
    ta = TypeAdapter(DRAG.union())
    assert isinstance(ta.validate_python({"law": "darcy", "K": 1e-4}), DarcyParams)


# --------------------------------------------------------------------------- relax_pair
def masses(n, h):
    return (1 - n) * RHO_S * h, n * RHO_W * h


@settings(max_examples=300, deadline=None)
@given(
    n=st.floats(0.01, 0.99), h=st.floats(1.0e-3, 20.0),
    v_s=st.floats(-50.0, 50.0), v_w=st.floats(-50.0, 50.0),
    log_vt=st.floats(-6.0, 1.0), dt=st.floats(1.0e-6, 1.0),
)
def test_exchange_equal_and_opposite(n, h, v_s, v_w, log_vt, dt):
    m_s, m_w = masses(n, h)
    c = aj_coeff(n, 10.0**log_vt, 1.0)
    a, b = I.relax_pair(v_s, v_w, m_s, m_w, c, dt, h)
    scale = abs(m_s * v_s) + abs(m_w * v_w) + 1.0e-300
    assert abs((m_s * a + m_w * b) - (m_s * v_s + m_w * v_w)) <= 1.0e-12 * scale
    # the relative velocity decays toward zero and never changes sign
    w0, w1 = v_w - v_s, b - a
    assert abs(w1) <= abs(w0) * (1 + 1e-12) + 1e-13 * (abs(v_s) + abs(v_w))
    assert w1 * w0 >= 0.0


@pytest.mark.parametrize("v_t", [1.0e-6, 1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2, 0.1, 1.0, 10.0])
@pytest.mark.parametrize("n", [0.28, 0.6])
def test_relaxation_rate_is_closed_form(v_t, n):
    h = 2.0
    m_s, m_w = masses(n, h)
    c = aj_coeff(n, v_t, 1.0)
    rate = c * (1 / ((1 - n) * RHO_S) + 1 / (n * RHO_W))  # 1/tau
    assert I.relax_rate(m_s, m_w, c, h) == pytest.approx(rate, rel=1e-12)
    assert I.relax_rate((1 - n) * RHO_S, n * RHO_W, c) == pytest.approx(rate, rel=1e-12)
    # a step with dt * rate = 1 measures the rate itself: -ln(w1/w0)/dt
    v_mix, w0 = 0.7, 3.0
    v_s, v_w = v_mix - m_w / (m_s + m_w) * w0, v_mix + m_s / (m_s + m_w) * w0
    dt1 = 1.0 / rate
    a, b = I.relax_pair(v_s, v_w, m_s, m_w, c, dt1, h)
    measured = -math.log((b - a) / (v_w - v_s)) / dt1
    assert measured == pytest.approx(rate, rel=1e-10)
    # dt = 0.01 s: stable at any stiffness, factor exp(-dt/tau), no overshoot
    dt = 0.01
    w = v_w - v_s
    vs, vw = v_s, v_w
    for _ in range(50):
        vs, vw = I.relax_pair(vs, vw, m_s, m_w, c, dt, h)
        w_new = vw - vs
        assert w_new * w >= 0.0 and abs(w_new) <= abs(w)
        expected = w * math.exp(-dt * rate)
        assert abs(w_new - expected) <= 1e-10 * abs(expected) + 4e-15 * (abs(vs) + abs(vw))
        w = w_new
    assert (m_s * vs + m_w * vw) == pytest.approx(m_s * v_s + m_w * v_w, rel=1e-13)


def test_relax_pair_2d_matches_scalar_and_limits():
    m_s, m_w = masses(0.4, 1.5)
    c = aj_coeff(0.4, 1e-3, 1.0)
    vs = np.array([1.0, -2.0])
    vw = np.array([4.0, 0.5])
    ref = [I.relax_pair(vs[k], vw[k], m_s, m_w, c, 0.01, 1.5) for k in range(2)]
    I.relax_pair_2d(vs, vw, m_s, m_w, c, 0.01, 1.5)
    assert np.array_equal(vs, [r[0] for r in ref]) and np.array_equal(vw, [r[1] for r in ref])
    # no drag: unchanged; infinite stiffness: both at the mixture velocity; a massless phase
    assert I.relax_pair(1.0, 3.0, m_s, m_w, 0.0, 1.0, 1.0) == (1.0, 3.0)
    a, b = I.relax_pair(1.0, 3.0, 1.0, 3.0, 1.0e30, 1.0, 1.0)
    assert a == pytest.approx(2.5) and b == pytest.approx(2.5)
    assert I.relax_pair(1.0, 3.0, 0.0, 2.0, c, 0.01, 1.0) == (3.0, 3.0)
    assert I.relax_pair(1.0, 3.0, 2.0, 0.0, c, 0.01, 1.0) == (1.0, 1.0)
