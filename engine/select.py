"""Choose the cheapest model the scene requires, and say why (recorded in summary.json)."""

from __future__ import annotations

import math

from engine.config import Scenario


def choose_pore_pressure(scn: Scenario, has_permeable: bool) -> tuple[str, str]:
    pp = scn.model.pore_pressure
    r = scn.release
    if pp.model != "auto":
        if pp.model == "cosine" and has_permeable:
            return "cosine", ("cosine requested; note: over a permeable zone the quarter-cosine "
                              "model drains the whole column (it cannot hold a profile)")
        return pp.model, f"{pp.model} requested"
    if has_permeable:
        return "fd", "permeable zones present: the basal drainage needs a pore-pressure profile (SPH-FD)"
    dry = r.p_rel == 0.0 and r.fluid_depth == 0.0 and pp.k_v is None and pp.c_v is None
    if dry:
        return "none", "dry mass: p_rel = 0, no fluid and no consolidation parameters"
    return "cosine", "no permeable zone: the single quarter-cosine mode (eq. 4.63) suffices"


def relaxation_time(scn: Scenario) -> float | None:
    """Drag relaxation time tau = 1 / (C (1/((1-n) rho_s) + 1/(n rho_w))) at the release porosity."""
    from engine.interaction import drag_coeff, relax_rate
    from engine.law_params import DRAG

    if scn.model.interaction is None:
        return None
    n = 1.0 - scn.release.solid_fraction
    if not 0 < n < 1:
        return None
    law = DRAG[scn.model.interaction.law]
    p = DRAG.pack(scn.model.interaction, scn.material.rho_s, scn.material.rho_w, scn.material.g)
    C = float(drag_coeff(law.law_id, n, p))
    return 1.0 / relax_rate((1 - n) * scn.material.rho_s, n * scn.material.rho_w, C)


def propagation_time(scn: Scenario, length: float, depth: float) -> float:
    """Time for a gravity wave to cross the release, L / sqrt(g h) (capped by end_time)."""
    c = math.sqrt(scn.material.g * max(depth, 1e-6))
    return min(length / c, scn.scenario.end_time)


def choose_phases(scn: Scenario, length: float = 1.0, depth: float = 1.0) -> tuple[int, str]:
    ph = scn.model.phases
    if ph != "auto":
        return int(ph), f"{ph} phase(s) requested"
    if scn.model.interaction is None:
        return 1, "no drag law given: one-phase mixture"
    if scn.release.fluid_depth > 0:
        return 2, f"free fluid ({scn.release.fluid_depth:g} m over the release): two phases"
    tau = relaxation_time(scn)
    T = propagation_time(scn, length, depth)
    if tau is not None and tau < 0.01 * T:
        return 1, (f"no free fluid and drag relaxation time {tau:.3g} s << propagation time {T:.3g} s: "
                   "the phases move together (one-phase mixture)")
    return 2, (f"drag relaxation time {tau:.3g} s is not far below the propagation time {T:.3g} s: "
               "two phases")
