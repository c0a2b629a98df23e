"""Bed entrainment rates (thesis section 2.4, eq. 2.115-2.120; MODEL.md section 6).

Every erosion law shares one signature::

    e_R = erosion(h, speed, tan_theta, params) -> float   # erosion rate, m/s, >= 0

* ``h``          flow depth (m), > 0
* ``speed``      depth-averaged speed (m/s), >= 0
* ``tan_theta``  tangent of the bed slope along the flow, positive downhill; the slope laws
                 (Egashira, Blanc) give 0 for a flat or adverse bed
* ``params``     float64 array: ``params[0] = rho_s`` (grain density, kg/m3),
                 ``params[1] = rho_w`` (fluid density, kg/m3), ``params[2:]`` the law's own
                 parameters in the order of its ``Params`` model.

``e_R = -dZ/dt`` is positive when the bed is lowered (eq. 2.115); the node's volume grows by
``e_R M / h`` (eq. 4.50) and the entrained mass joins at rest. Where there is no erodible
layer left the solver does not call the law. Laws are looked up by name in
``EROSION_LAWS``; ``law_id`` selects the branch of the Numba dispatcher ``erosion_rate``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, Field, model_validator

from engine.rheology import params_union, parse_entry

# Index of the first law-specific parameter in the params array.
E0 = 2


class ErosionParams(BaseModel):
    """Base of every erosion law's parameter model; ``pack`` gives the float array after E0."""

    model_config = ConfigDict(extra="forbid")

    def pack(self) -> list[float]:
        return []


# --------------------------------------------------------------------------- none
class NoErosionParams(ErosionParams):
    """No entrainment: ``e_R = 0`` (eq. 2.115 with a fixed bed)."""

    law: Literal["none"] = "none"


@njit(cache=True, fastmath=False)
def erosion_none(h, speed, tan_theta, params):
    return 0.0


# --------------------------------------------------------------------------- hungr
class HungrParams(ErosionParams):
    """Hungr et al. (2005): ``e_R = E_s h vbar`` (eq. 2.116), volume growing as
    ``V = V_0 exp(E_s l)`` along the path; ``E_s = ln(V_f/V_0)/l`` (eq. 2.117, ``hungr_Es``)."""

    law: Literal["hungr"] = "hungr"
    E_s: float = Field(
        ..., ge=0.0, le=1.0,
        description="E_s: growth rate (1/m), 0 <= E_s <= 1, no default (Yu Tung Road 0.001); eq. 2.116-2.117.",
    )

    def pack(self) -> list[float]:
        return [self.E_s]


def hungr_Es(V0: float, Vf: float, l: float) -> float:
    """Growth rate ``E_s = ln(V_f / V_0) / l`` (1/m) of eq. 2.117 from the volume entering
    (V0, m3) and leaving (Vf >= V0, m3) an erosion zone of path length l (m)."""
    if not (V0 > 0.0 and Vf >= V0 and l > 0.0):
        raise ValueError("hungr_Es needs V0 > 0, Vf >= V0 and l > 0")
    return math.log(Vf / V0) / l


@njit(cache=True, fastmath=False)
def erosion_hungr(h, speed, tan_theta, params):
    return params[E0] * h * speed


# --------------------------------------------------------------------------- egashira
class EgashiraParams(ErosionParams):
    """Egashira (1993): ``e_R = K C* vbar tan(theta - theta_e)``, 0 where theta <= theta_e
    (eq. 2.118), with the equilibrium slope of eq. 2.119,
    ``tan(theta_e) = (rho_s - rho_w) c / ((rho_s - rho_w) c + rho_w) tan(phi)``. The thesis writes
    ``rho`` in the denominator; as in Egashira's and Takahashi's original it is the interstitial
    fluid density, so that the denominator is the density of the flow at concentration c."""

    law: Literal["egashira"] = "egashira"
    K: float = Field(
        ..., gt=0.0, le=10.0,
        description="K: empirical factor (-), 0 < K <= 10, no default; eq. 2.118.",
    )
    C_star: float = Field(
        ..., gt=0.0, le=1.0,
        description="C*: sediment concentration by volume of the bed (-), 0 < C* <= 1, no default; eq. 2.118.",
    )
    c: float = Field(
        ..., gt=0.0, lt=1.0,
        description="c: sediment concentration by volume of the flow (-), 0 < c < 1, no default; eq. 2.119.",
    )
    phi_deg: float | None = Field(
        None, gt=0.0, lt=90.0,
        description="phi: internal friction angle of the bed (deg), ~ phi_B, 0 < phi < 90; eq. 2.119. Give phi_deg or mu.",
    )
    mu: float | None = Field(
        None, gt=0.0, lt=10.0,
        description="tan(phi): friction coefficient of the bed (-), 0 < mu < 10; eq. 2.119.",
    )

    @model_validator(mode="after")
    def _one_of(self):
        if (self.phi_deg is None) == (self.mu is None):
            raise ValueError("give exactly one of phi_deg or mu")
        return self

    def tan_phi(self) -> float:
        return self.mu if self.mu is not None else math.tan(math.radians(self.phi_deg))

    def pack(self) -> list[float]:
        return [self.K, self.C_star, self.c, self.tan_phi()]


@njit(cache=True, fastmath=False)
def egashira_tan_theta_e(params):
    """``tan(theta_e)`` of eq. 2.119."""
    buoy = (params[0] - params[1]) * params[E0 + 2]
    return buoy / (buoy + params[1]) * params[E0 + 3]


@njit(cache=True, fastmath=False)
def erosion_egashira(h, speed, tan_theta, params):
    te = egashira_tan_theta_e(params)
    if not tan_theta > te:
        return 0.0
    # tan(theta - theta_e) = (tan theta - tan theta_e) / (1 + tan theta tan theta_e)
    return params[E0] * params[E0 + 1] * speed * (tan_theta - te) / (1.0 + tan_theta * te)


# --------------------------------------------------------------------------- blanc
class BlancParams(ErosionParams):
    """Blanc (2008): ``e_R = K h vbar tan(theta)^2.5`` (eq. 2.120), 0 on a flat or adverse bed."""

    law: Literal["blanc"] = "blanc"
    K: float = Field(
        ..., ge=0.0, le=10.0,
        description="K: empirical factor (1/m), 0 <= K <= 10, no default; eq. 2.120.",
    )

    def pack(self) -> list[float]:
        return [self.K]


@njit(cache=True, fastmath=False)
def erosion_blanc(h, speed, tan_theta, params):
    if not tan_theta > 0.0:
        return 0.0
    return params[E0] * h * speed * tan_theta**2.5


# --------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class ErosionLaw:
    """One entry of the registry."""

    law_id: int
    name: str
    func: object
    params: type[ErosionParams]
    equation: str


EROSION_LAWS: dict[str, ErosionLaw] = {
    "none": ErosionLaw(0, "none", erosion_none, NoErosionParams, "2.115"),
    "hungr": ErosionLaw(1, "hungr", erosion_hungr, HungrParams, "2.116-2.117"),
    "egashira": ErosionLaw(2, "egashira", erosion_egashira, EgashiraParams, "2.118-2.119"),
    "blanc": ErosionLaw(3, "blanc", erosion_blanc, BlancParams, "2.120"),
}


@njit(cache=True)
def erosion_rate(law_id, h, speed, tan_theta, params):
    """Dispatch by ``law_id`` (the registry's ids): the erosion rate e_R (m/s)."""
    if law_id == 0:
        return erosion_none(h, speed, tan_theta, params)
    elif law_id == 1:
        return erosion_hungr(h, speed, tan_theta, params)
    elif law_id == 2:
        return erosion_egashira(h, speed, tan_theta, params)
    elif law_id == 3:
        return erosion_blanc(h, speed, tan_theta, params)
    return np.nan


def pack_params(p: ErosionParams, rho_s: float, rho_w: float) -> np.ndarray:
    """The float64 params array of the common signature."""
    return np.array([rho_s, rho_w, *p.pack()], dtype=np.float64)


def erosion_params_union() -> Any:
    """Discriminated union (on ``law``) over every erosion law's Params, for the scenario schema."""
    return params_union([law.params for law in EROSION_LAWS.values()])


def parse_erosion(d: dict, field: str) -> ErosionParams:
    """Parse an erosion law table (``{"law": "hungr", "E_s": 0.001}``) of scenario ``field``."""
    return parse_entry(EROSION_LAWS, d, field, "erosion law")  # type: ignore[return-value]
