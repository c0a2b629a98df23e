"""A scenario assembled into the solver's inputs: the model chosen for the scene, the basal
stress convention, the Physics, Numerics and Particles (one or two phases), the entrainment
step and the integrator. ``engine/api.py`` is the entry point that calls it."""

from __future__ import annotations

import numpy as np

from engine.config import Scenario, c_v_of, is_saturated, oedometric_modulus
from engine.kernels import KERNELS, lattice_sum
from engine.law_params import DRAG, EROSION, RHEOLOGY, ManningParams
from engine.rheology import LAWS
from engine.scene import Scene
from engine.select import choose_phases, choose_pore_pressure
from engine.solver import Numerics, Particles, Physics


def basal_stress(scn: Scenario, phases: int = 1) -> tuple[bool, str]:
    """(saturated, the normal stress the basal laws act on): a saturated mixture's grain
    contacts carry the buoyant weight rho' = rho - rho_w (thesis eq. 2.81, 2.101), so a given mu
    means about half the friction it means on the total stress (RAMMS, AvaFrame); a dry
    material (``solid_fraction = 1`` or ``material.saturated = false``) carries the total."""
    saturated = is_saturated(scn)
    if phases == 2:
        return True, "effective (two phases: the grain contacts carry (rho_s - rho_w) g h_s minus the excess pore pressure)"
    if saturated:
        return True, "effective (saturated: rho' = rho - rho_w)"
    return False, "total"


def model_choice(scn: Scenario, scene: Scene) -> dict:
    length = float(np.ptp(scene.x[:, 0])) + scene.spacing
    phases, why_ph = choose_phases(scn, length, float(scene.h0.max()))
    pp, why_pp = choose_pore_pressure(scn, scene.drained is not None and bool(scene.drained.any()))
    return {"phases": phases, "phases_reason": why_ph, "pore_pressure": pp, "pore_pressure_reason": why_pp}


def drag_conductivity(scn: Scenario) -> float | None:
    """The hydraulic conductivity K (m/s) the drag law implies at the release porosity, the
    default of ``pore_pressure.K``: Darcy's own K (eq. 3.172), or for Anderson-Jackson the K at
    which Darcy equals it (``interaction.equivalent_K``, eq. 3.174); None for other laws or
    without a drag law or pore water."""
    law = scn.model.interaction
    n = 1.0 - scn.release.solid_fraction
    if law is None or not 0.0 < n < 1.0:
        return None
    if law.law == "darcy":
        return float(law.K)
    if law.law == "anderson_jackson":
        from engine.interaction import equivalent_K

        mat = scn.material
        return float(equivalent_K(n, law.V_T, law.m, mat.rho_s, mat.rho_w))
    return None


def stop_length(scene: Scene) -> float:
    """The reach under which ``energy_and_reach`` takes a creeping tail for at rest, and the
    travel of the fastest 1 % of the volume that sets ``energy_and_front``'s window (with the
    footprint's gaps between growths): one DTM cell
    (1D: along x), the resolution of every raster the run writes."""
    ter = scene.terrain
    return float(min(ter.dx, ter.dy)) if ter.z.shape[0] > 1 else float(ter.dx)


def mixture_density(scn: Scenario) -> float:
    """Density of the flowing column (kg/m3): solid_fraction rho_s + (1 - solid_fraction) rho_w
    (a dry flow, solid_fraction = 1, has rho_s), one constant per one-phase run."""
    r, mat = scn.release, scn.material
    return float(r.solid_fraction * mat.rho_s + (1.0 - r.solid_fraction) * mat.rho_w)


def prepare(scn: Scenario, scene: Scene):
    """Physics, Numerics and Particles of a scenario (the solver's inputs)."""
    dim = scn.scenario.dimension
    mat = scn.material
    r = scn.release
    rho = mixture_density(scn)
    saturated = is_saturated(scn)
    rho_b = rho - mat.rho_w if saturated else rho
    lp = scn.model.rheology
    law = LAWS[lp.law]
    params = RHEOLOGY.pack(lp, rho, rho_b, mat.g)
    choice = model_choice(scn, scene)
    pp = scn.model.pore_pressure
    c_v = c_v_of(scn, drag_conductivity(scn))
    E_m = oedometric_modulus(pp)
    scheme = {"ftcs": 0, "theta": 1, "cn": 1, "auto": 2}[pp.scheme]
    fd_init = 0  # read by the FD columns only
    if choice["pore_pressure"] == "fd":
        # the FD kernels load for runs with FD columns only
        from engine.fd_column import INIT_PROFILES

        fd_init = INIT_PROFILES[pp.initial_profile]
    phys = Physics(g=mat.g, rho=rho, rho_b=rho_b, rho_w=mat.rho_w, law_id=law.law_id, law_params=params,
                   curvature=scn.model.curvature, pore_model=choice["pore_pressure"], c_v=c_v, E_m=E_m,
                   nz=pp.nz, fd_scheme=scheme, fd_theta=pp.theta, drained=scene.drained,
                   fd_init=fd_init, fd_porosity=pp.porosity_source,
                   unload_to_zero=pp.unloading == "to_zero")
    res = scn.numerics.resolved(dim)
    nm = scn.numerics
    num = Numerics(dim=dim, kernel_id=KERNELS[nm.kernel], integrator=res["integrator"], cfl=res["cfl"],
                   alpha=nm.artificial_viscosity, velocity_mixing=nm.velocity_mixing, shepard=nm.height == "shepard", smoothing=nm.smoothing,
                   stop_ke_fraction=nm.stop_ke_fraction, max_steps=nm.max_steps,
                   time_step=res["time_step"], stop_rule=nm.stop_rule, stop_length=stop_length(scene),
                   neighbour_skin=nm.neighbour_skin,
                   threads=nm.threads,
                   hsm_max_factor=nm.smoothing_max_factor or (50.0 if dim == 1 else 2.0),
                   kernel_scale=1.0 / lattice_sum(KERNELS[nm.kernel], dim, nm.smoothing_factor))
    N = scene.n
    cos = scene.h0 / scene.H0
    hsm0 = nm.smoothing_factor * scene.spacing
    if choice["phases"] == 2:
        return _prepare_two_phase(scn, scene, phys, num, choice, lp, law, hsm0)
    pb = np.zeros(N)
    if choice["pore_pressure"] != "none":
        pb = r.p_rel * rho_b * mat.g * cos * scene.h0
    P = Particles(x=scene.x.copy(), v=np.zeros((N, 2)), vol=scene.vol.copy(), H=scene.H0.copy(),
                  hsm=np.full(N, hsm0), pb=pb, active=np.ones(N, np.bool_))
    return phys, num, P, choice


def _prepare_two_phase(scn, scene, phys, num, choice, lp, law, hsm0):
    """Solid and fluid node sets on the release lattice; per-phase laws and the drag law."""
    mat = scn.material
    r = scn.release
    por0 = 1.0 - r.solid_fraction
    rho = phys.rho
    cos = scene.h0 / scene.H0
    fl = scn.model.fluid_rheology or ManningParams(n=0.02)
    flaw = LAWS[fl.law]
    fparams = RHEOLOGY.pack(fl, mat.rho_w, mat.rho_w, mat.g)
    # the solid's law: grain contacts carry rho_s h_s g cos - (hydrostatic + excess) pore pressure;
    # the turbulent / viscous terms use the mixture density
    sparams = RHEOLOGY.pack(lp, rho, mat.rho_s, mat.g)
    k = max(len(sparams), len(fparams))
    P2 = np.zeros((2, k))
    P2[0, :len(sparams)] = sparams
    P2[1, :len(fparams)] = fparams
    phys.law_ids = np.array([law.law_id, flaw.law_id], np.int64)
    phys.params2 = P2
    phys.rho_f = np.array([mat.rho_s, mat.rho_w])
    phys.rho_s = mat.rho_s
    phys.por0 = por0
    drag = scn.model.interaction
    phys.drag_law = DRAG[drag.law].law_id
    phys.drag_params = DRAG.pack(drag, mat.rho_s, mat.rho_w, mat.g)
    Ns = scene.n
    area = scene.vol / scene.H0
    H_s = (1.0 - por0) * scene.H0
    H_w = por0 * scene.H0 + r.fluid_depth / cos
    x = np.concatenate((scene.x, scene.x))
    vol = np.concatenate((area * H_s, area * H_w))
    H = np.concatenate((H_s, H_w))
    phase = np.concatenate((np.zeros(Ns, np.int8), np.ones(Ns, np.int8)))
    pb = np.zeros(2 * Ns)
    if choice["pore_pressure"] != "none":
        pb[:Ns] = r.p_rel * phys.rho_b * mat.g * cos * scene.h0
    hsm = np.full(2 * Ns, hsm0)
    P = Particles(x=x, v=np.zeros((2 * Ns, 2)), vol=vol, H=H, hsm=hsm, pb=pb,
                  active=np.ones(2 * Ns, np.bool_), phase=phase)
    return phys, num, P, choice


def make_entrainment(scn: Scenario, scene: Scene):
    """The entrainment step of the scenario, or None (no law, or no erodible zone)."""
    law = EROSION[scn.model.erosion.law]
    if law.name == "none" or scene.erodible is None:
        return None
    from engine.erosion import Entrainment  # its kernels load for runs with entrainment only

    params = EROSION.pack(scn.model.erosion, scn.material.rho_s, scn.material.rho_w, scn.material.g)
    por_bed = 1.0 - scn.release.solid_fraction
    return Entrainment(scene.terrain, scene.erodible, law.law_id, params, por_bed=por_bed)


def prepare_integrator(scn):
    return scn.numerics.resolved(scn.scenario.dimension)["integrator"]
