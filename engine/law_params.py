"""The law tables: every basal, drag and erosion law's parameters and its entry (no Numba).

A law is one entry of its kind's ``LawTable``: its name, its parameter model, the thesis
equation it implements and what it is valid for. Its kernel id is its position in the table,
and the kernel modules (``engine.rheology``, ``engine.interaction``, ``engine.erosion_laws``)
bind each name to its Numba kernel with ``LawTable.bind`` and dispatch on the id constants
the table exports. Adding a law is one entry here, its kernel and its branch in the kernel
module's dispatcher, and its row in the contract test (which checks that every entry
dispatches to its own kernel).

Each parameter model documents symbol, units, default, valid range and thesis equation, and
``pack`` gives the law's own parameters in the order its kernel reads them, after the
table's head (``LawTable.head``: the densities and g, the same three for every kind).
The scenario schema (``engine.config``) uses ``LawTable.union()``, the discriminated union on
``law``, so the JSON Schema shows every law with its fields. This module imports pydantic and
numpy only: validating a scenario does not load the numerics.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator


class LawParams(BaseModel):
    """Base of every law's parameter model; ``pack`` gives the law's own parameters."""

    model_config = ConfigDict(extra="forbid")

    def pack(self) -> list[float]:
        return []


# =========================================================================== basal laws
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


# --------------------------------------------------------------------------- manning
class ManningParams(LawParams):
    """Chezy-Manning turbulent channel friction ``tau_B = rho g n^2 vbar^2 / h^(1/3)`` (eq. 2.104;
    the thesis prints ``rho g n^2 |v| v / h^(7/3)``, which is not a stress; this is the form of
    docs/model.md section 4, which gives Manning's ``vbar = h^(2/3) sqrt(sin(theta)) / n`` on a steady slope)."""

    law: Literal["manning"] = "manning"
    n: float = Field(
        ..., gt=0.0, le=1.0,
        description="n_M: Manning roughness (s m^-1/3), 0 < n <= 1, no default (water 0.01-0.05, debris 0.05-0.2); eq. 2.104.",
    )

    def pack(self) -> list[float]:
        return [self.n]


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

# =========================================================================== drag laws
# --------------------------------------------------------------------------- darcy
class DarcyParams(LawParams):
    """Darcy: ``R = n^2 / k_w (v_w - v_s)``, ``k_w = K / (rho_w g)`` (eq. 3.170-3.173)."""

    law: Literal["darcy"] = "darcy"
    K: float = Field(
        ..., gt=0.0, le=1.0,
        description="K: hydraulic conductivity (m/s), 0 < K <= 1, no default; eq. 3.172-3.173.",
    )

    def pack(self) -> list[float]:
        return [self.K]


# --------------------------------------------------------------------------- anderson-jackson
class AndersonJacksonParams(LawParams):
    """Anderson-Jackson (Pitman-Le): ``R = n (1-n) / (V_T n^m) (rho_s - rho_w) g (v_w - v_s)``
    (eq. 3.174). Equals Darcy with ``K = equivalent_K(n, V_T, m, rho_s, rho_w)``."""

    law: Literal["anderson_jackson"] = "anderson_jackson"
    V_T: float = Field(
        ..., gt=0.0, le=100.0,
        description="V_T: terminal (settling) velocity (m/s), 0 < V_T <= 100, no default "
        "(thesis cases 1e-4 to 0.75); eq. 3.174.",
    )
    m: float = Field(
        1.0, ge=0.0, le=10.0,
        description="m: porosity exponent (-), 0 <= m <= 10, default 1 (thesis dam break); eq. 3.174.",
    )

    def pack(self) -> list[float]:
        return [self.V_T, self.m]


# --------------------------------------------------------------------------- kozeny-carman
class KozenyCarmanParams(LawParams):
    """Kozeny-Carman: Darcy with ``K = K0 n^3 / (1 - n^2)`` (eq. 3.176), i.e.
    ``R = (1 - n^2)/n rho_w g / K0 (v_w - v_s)``. The thesis's eq. 3.175 prints
    ``(1-n^2)/n / K0`` without ``rho_w g``: its K0 is then a permeability ``K0 / (rho_w g)``
    (L^3 T / M, eq. 3.171-3.172); here K0 is a hydraulic conductivity (m/s) as in Darcy.
    ``form = "classical"`` uses the textbook ``K = K0 n^3 / (1 - n)^2`` instead."""

    law: Literal["kozeny_carman"] = "kozeny_carman"
    K0: float = Field(
        ..., gt=0.0, le=1.0,
        description="K0: reference hydraulic conductivity (m/s), 0 < K0 <= 1, no default; eq. 3.175-3.176.",
    )
    form: Literal["thesis", "classical"] = Field(
        "thesis",
        description="form: 'thesis' K = K0 n^3/(1-n^2) (eq. 3.176) or 'classical' K = K0 n^3/(1-n)^2; default thesis.",
    )

    def pack(self) -> list[float]:
        return [self.K0, 1.0 if self.form == "classical" else 0.0]

# =========================================================================== erosion laws
# --------------------------------------------------------------------------- none
class NoErosionParams(LawParams):
    """No entrainment: ``e_R = 0`` (eq. 2.115 with a fixed bed)."""

    law: Literal["none"] = "none"


# --------------------------------------------------------------------------- hungr
class HungrParams(LawParams):
    """Hungr et al. (2005): ``e_R = E_s h vbar`` (eq. 2.116), volume growing as
    ``V = V_0 exp(E_s l)`` along the path; ``E_s = ln(V_f/V_0)/l`` (eq. 2.117, ``hungr_Es``)."""

    law: Literal["hungr"] = "hungr"
    E_s: float = Field(
        ..., ge=0.0, le=1.0,
        description="E_s: growth rate (1/m), 0 <= E_s <= 1, no default (Yu Tung Road 0.001); eq. 2.116-2.117.",
    )

    def pack(self) -> list[float]:
        return [self.E_s]


# --------------------------------------------------------------------------- egashira
class EgashiraParams(LawParams):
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


# --------------------------------------------------------------------------- blanc
class BlancParams(LawParams):
    """Blanc (2008): ``e_R = K h vbar tan(theta)^2.5`` (eq. 2.120), 0 on a flat or adverse bed."""

    law: Literal["blanc"] = "blanc"
    K: float = Field(
        ..., ge=0.0, le=10.0,
        description="K: empirical factor (1/m), 0 <= K <= 10, no default; eq. 2.120.",
    )

    def pack(self) -> list[float]:
        return [self.K]


# =========================================================================== the tables
@dataclass(frozen=True)
class Law:
    """One entry of a law table."""

    name: str
    params: type[LawParams]
    equation: str  # thesis equation(s)
    holds_at_rest: bool = False  # a yield-stress / frictional law holds a mass at rest below yield
    phases: tuple[str, ...] = ()  # basal laws: which of "mixture", "solid", "fluid" it is valid for
    law_id: int = -1  # its position in the table
    func: Any = None  # its kernel, once bound (``LawTable.bind``)


class LawTable(Mapping):
    """The laws of one kind, by name, with ids by position (see the module)."""

    def __init__(self, kind: str, head: tuple[str, ...], laws: list[Law]):
        self.kind = kind
        self.head = head
        self.first = len(head)  # index of the first law-specific parameter in the packed array
        self._laws = {law.name: dataclasses.replace(law, law_id=i) for i, law in enumerate(laws)}
        for law in self._laws.values():
            if law.params.model_fields["law"].default != law.name:
                raise TypeError(f"{law.params.__name__}.law must default to {law.name!r}")

    def __getitem__(self, name: str) -> Law:
        return self._laws[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._laws)

    def __len__(self) -> int:
        return len(self._laws)

    @property
    def ids(self) -> dict[str, int]:
        return {name: law.law_id for name, law in self._laws.items()}

    def bind(self, kernels: dict[str, Any]) -> LawTable:
        """The same table with each law's kernel; every law needs one, and no other name."""
        if set(kernels) != set(self._laws):
            raise TypeError(f"{self.kind} kernels {sorted(kernels)} do not match the table {sorted(self._laws)}")
        bound = LawTable.__new__(LawTable)
        bound.kind, bound.head, bound.first = self.kind, self.head, self.first
        bound._laws = {n: dataclasses.replace(law, func=kernels[n]) for n, law in self._laws.items()}
        return bound

    def union(self) -> Any:
        """The pydantic discriminated union (on ``law``) of the table's parameter models."""
        models = tuple(law.params for law in self._laws.values())
        return Annotated[Union[models], Field(discriminator="law")]  # noqa: UP007

    def check_name(self, d: Any, field: str) -> None:
        """ValueError naming ``field`` unless ``d`` is a table naming a known law."""
        known = ", ".join(self._laws)
        if isinstance(d, LawParams):
            d = {"law": getattr(d, "law", None)}
        if not isinstance(d, dict) or "law" not in d:
            raise ValueError(f"{field}: missing key 'law'; known {self.kind}s: {known}")
        if d["law"] not in self._laws:
            raise ValueError(f"{field}: unknown {self.kind} '{d['law']}'; known {self.kind}s: {known}")

    def parse(self, d: Any, field: str) -> LawParams:
        """Validate ``{"law": name, **params}``; ValueError names ``field``."""
        self.check_name(d, field)
        try:
            return self._laws[d["law"]].params.model_validate(d)
        except ValidationError as e:
            raise ValueError(f"{field}: invalid parameters for {self.kind} '{d['law']}': {e}") from None

    def pack(self, p: LawParams, *head: float) -> np.ndarray:
        """The float64 params array of the kernels' common signature: the head, then ``p.pack()``."""
        if len(head) != len(self.head):
            raise TypeError(f"{self.kind}: the head is {self.head}, got {len(head)} values")
        return np.array([*head, *p.pack()], dtype=np.float64)


# Every kind packs the same head, so its kernels read their own parameters from index 3.
HEAD = ("rho", "rho_b", "g")  # basal laws: column density, density on the grain contacts, g
TWO_DENSITIES = ("rho_s", "rho_w", "g")  # drag and erosion: grain and fluid densities, g

RHEOLOGY = LawTable("law", HEAD, [
    Law("frictional", FrictionalParams, "2.101-2.102", True, ("mixture", "solid")),
    Law("voellmy", VoellmyParams, "2.99", True, ("mixture", "solid")),
    Law("newtonian", NewtonianParams, "2.55", False, ("mixture", "fluid")),
    Law("bagnold", BagnoldParams, "2.57-2.62", False, ("mixture", "solid")),
    Law("bingham", BinghamParams, "2.63-2.71", True, ("mixture",)),
    Law("herschel_bulkley", HerschelBulkleyParams, "2.91", True, ("mixture",)),
    Law("frictional_viscous", FrictionalViscousParams, "2.92-2.98", True, ("mixture", "solid")),
    Law("manning", ManningParams, "2.104", False, ("mixture", "fluid")),
    Law("perzyna", PerzynaParams, "2.105-2.111", True, ("mixture", "solid")),
    Law("perzyna_variant", PerzynaVariantParams, "2.112-2.114", True, ("mixture", "solid")),
])

DRAG = LawTable("drag law", TWO_DENSITIES, [
    Law("darcy", DarcyParams, "3.170-3.173"),
    Law("anderson_jackson", AndersonJacksonParams, "3.174"),
    Law("kozeny_carman", KozenyCarmanParams, "3.175-3.176"),
])

EROSION = LawTable("erosion law", TWO_DENSITIES, [
    Law("none", NoErosionParams, "2.115"),
    Law("hungr", HungrParams, "2.116-2.117"),
    Law("egashira", EgashiraParams, "2.118-2.119"),
    Law("blanc", BlancParams, "2.120"),
])

RheologyLaw = RHEOLOGY.union()
DragLaw = DRAG.union()
ErosionLaw = EROSION.union()
