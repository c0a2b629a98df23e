"""Choose the cheapest model the scene requires, and say why (recorded in summary.json)."""

from __future__ import annotations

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


def choose_phases(scn: Scenario) -> tuple[int, str]:
    ph = scn.model.phases
    if ph != "auto":
        return int(ph), f"{ph} phase(s) requested"
    return 1, "no free fluid: one-phase mixture"
