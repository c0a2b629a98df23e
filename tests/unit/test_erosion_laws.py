"""Entrainment rates (engine.erosion_laws; docs/model.md section 7, eq. 2.116-2.120)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import TypeAdapter

from engine import erosion_laws as E
from engine.law_params import EROSION, NoErosionParams

RHO_S, RHO_W = 2650.0, 1000.0
CASES = {
    "none": {},
    "hungr": {"E_s": 0.005},
    "egashira": {"K": 0.06, "C_star": 0.6, "c": 0.4, "phi_deg": 35.0},
    "blanc": {"K": 0.01},
}


def packed(name, **over):
    return EROSION.pack(EROSION.parse({"law": name, **CASES[name], **over}, "test"), RHO_S, RHO_W, 9.81)


def rate(name, h, speed, tan_theta, prm):
    return E.erosion_rate(E.EROSION_LAWS[name].law_id, h, speed, tan_theta, prm)


def test_registry():
    assert set(CASES) == set(E.EROSION_LAWS)
    assert sorted(e.law_id for e in E.EROSION_LAWS.values()) == list(range(len(E.EROSION_LAWS)))
    for name, law in E.EROSION_LAWS.items():
        assert law.name == name and law.params.model_config.get("extra") == "forbid"
        for fname, f in law.params.model_fields.items():
            assert fname == "law" or (f.description and "eq." in f.description)
        prm = packed(name)
        assert rate(name, 1.2, 3.0, 0.4, prm) == law.func(1.2, 3.0, 0.4, prm)


@pytest.mark.parametrize("name", sorted(CASES))
@settings(max_examples=150, deadline=None)
@given(h=st.floats(1.0e-3, 20.0), speed=st.floats(0.0, 50.0), t=st.floats(-3.0, 5.0))
def test_non_negative_finite_and_zero_at_rest(name, h, speed, t):
    prm = packed(name)
    e = rate(name, h, speed, t, prm)
    assert math.isfinite(e) and e >= 0.0
    assert rate(name, h, 0.0, t, prm) == 0.0


def test_closed_forms():
    h, v, t = 1.5, 4.0, math.tan(math.radians(25.0))
    assert rate("hungr", h, v, t, packed("hungr")) == pytest.approx(0.005 * h * v, rel=1e-14)
    assert rate("blanc", h, v, t, packed("blanc")) == pytest.approx(0.01 * h * v * t**2.5, rel=1e-14)
    assert rate("blanc", h, v, -t, packed("blanc")) == 0.0
    # Egashira: tan(theta_e) = (rho_s-rho_w) c / ((rho_s-rho_w) c + rho_w) tan(phi)
    te = 1650.0 * 0.4 / (1650.0 * 0.4 + 1000.0) * math.tan(math.radians(35.0))
    theta_e = math.atan(te)
    assert E.egashira_tan_theta_e(packed("egashira")) == pytest.approx(te, rel=1e-14)
    th = math.radians(30.0)
    assert rate("egashira", h, v, math.tan(th), packed("egashira")) == pytest.approx(
        0.06 * 0.6 * v * math.tan(th - theta_e), rel=1e-12)
    # zero at and below the equilibrium slope
    assert rate("egashira", h, v, te, packed("egashira")) == 0.0
    assert rate("egashira", h, v, 0.9 * te, packed("egashira")) == 0.0
    assert rate("egashira", h, v, 1.01 * te, packed("egashira")) > 0.0


def test_hungr_Es():
    assert E.hungr_Es(1000.0, 1000.0 * math.exp(0.5), 100.0) == pytest.approx(0.005, rel=1e-14)
    for bad in [(0.0, 10.0, 1.0), (10.0, 5.0, 1.0), (10.0, 20.0, 0.0)]:
        with pytest.raises(ValueError):
            E.hungr_Es(*bad)


def test_hungr_volume_growth_closed_form():
    """dV/dl = e_R A / v = E_s V along the path (area A, depth h = V/A): V0 exp(E_s l)."""
    prm = packed("hungr")
    area, v = 500.0, 6.0

    def dv_dl(vol):
        return rate("hungr", vol / area, v, 0.3, prm) * area / v

    vol, n_steps, length = 1000.0, 200, 100.0
    dl = length / n_steps
    for _ in range(n_steps):  # RK4 in path length
        k1 = dv_dl(vol)
        k2 = dv_dl(vol + 0.5 * dl * k1)
        k3 = dv_dl(vol + 0.5 * dl * k2)
        k4 = dv_dl(vol + dl * k3)
        vol += dl / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert vol == pytest.approx(1000.0 * math.exp(0.005 * 100.0), rel=1e-4)
    assert round(vol, 1) == 1648.7


def test_parse_erosion():
    with pytest.raises(ValueError) as e:
        EROSION.parse({"law": "takahashi"}, "model.erosion")
    assert "model.erosion" in str(e.value) and all(n in str(e.value) for n in E.EROSION_LAWS)
    with pytest.raises(ValueError, match="model.erosion"):
        EROSION.parse({"law": "hungr", "E_s": -1.0}, "model.erosion")
    with pytest.raises(ValueError, match="model.erosion"):
        EROSION.parse({"law": "egashira", "K": 0.1, "C_star": 0.6, "c": 0.3}, "model.erosion")
    ta = TypeAdapter(EROSION.union())
    assert isinstance(ta.validate_python({"law": "none"}), NoErosionParams)
    assert EROSION.parse({"law": "none"}, "model.erosion").pack() == []
