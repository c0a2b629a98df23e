"""The one entry point every front end uses: ``inspect`` and ``run`` a scenario.

``run(scn, base_dir, out_dir, progress)`` builds the scene, chooses the model, simulates
and writes every output file into ``out_dir`` atomically (a temporary sibling folder,
renamed at the end), so a failed or refused run leaves nothing half-written.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import time
import uuid
from pathlib import Path

import numpy as np

from engine import io
from engine.config import Scenario, c_v_of, canonical_json, load_scenario  # noqa: F401 - re-export
from engine.errors import ScenarioError
from engine.fd_column import INIT_PROFILES
from engine.kernels import KERNELS, lattice_sum
from engine.law_params import DRAG, EROSION, RHEOLOGY, ManningParams
from engine.outputs import Recorder
from engine.rheology import LAWS
from engine.scene import Scene, build_scene
from engine.select import choose_phases, choose_pore_pressure
from engine.solver import STOP_REASONS, Cancelled, Numerics, Particles, Physics, simulate

__all__ = ["Cancelled", "inspect", "run", "prepare", "load_scenario", "canonical_json", "simulate_scenario",
           "raster_header"]

raster_header = io.raster_header  # a raster's size, bands and blocks from its header (limits before reading)

# every run writes these (in the order the API lists them: service/views.py run_products)
PRODUCTS = ["deposit_depth.tif", "max_depth.tif", "max_speed.tif", "max_pore_pressure.tif", "final_pore_pressure.tif",
            "max_p_rel.tif", "final_p_rel.tif", "erosion_depth.tif", "summary.json", "timeseries.csv", "snapshots.nc",
            "quicklook.png"]
# written besides where the scenario has an [observed] event
OBSERVED_PRODUCTS = ["scores.json"]


def inspect(scn: Scenario, base_dir: Path | str | None = None,
            particle_limit: tuple[int, str] | None = None) -> dict:
    """Validate the scenario's rasters and geometry without running; counts for limits.
    ``particle_limit`` = (count, name): refused before the particles are made (``build_scene``)."""
    scene = build_scene(scn, base_dir, particle_limit=particle_limit)
    model = _model_choice(scn, scene)
    saturated, stress = basal_stress(scn, model["phases"])
    return {"n_particles": int(scene.n), "n_cells": int(scene.terrain.z.size), "crs": scene.terrain.crs,
            "dimension": scn.scenario.dimension, "spacing_m": scene.spacing,
            "volume_m3": float(scene.M.sum()), "model": model,
            "material": {"saturated": saturated, "basal_stress": stress}}


def basal_stress(scn: Scenario, phases: int = 1) -> tuple[bool, str]:
    """(saturated, the normal stress the basal laws act on): a saturated mixture's grain
    contacts carry the buoyant weight rho' = rho - rho_w (thesis eq. 2.81, 2.101), so a given mu
    means about half the friction it means on the total stress (RAMMS, AvaFrame); a dry
    material (``solid_fraction = 1`` or ``material.saturated = false``) carries the total."""
    mat, r = scn.material, scn.release
    n = 1.0 - r.solid_fraction
    saturated = mat.saturated if mat.saturated is not None else (n > 0 and mat.rho_w > 0)
    if phases == 2:
        return True, "effective (two phases: the grain contacts carry (rho_s - rho_w) g h_s minus the excess pore pressure)"
    if saturated:
        return True, "effective (saturated: rho' = rho - rho_w)"
    return False, "total"


def _model_choice(scn: Scenario, scene: Scene) -> dict:
    length = float(np.ptp(scene.x[:, 0])) + scene.spacing
    phases, why_ph = choose_phases(scn, length, float(scene.h0.max()))
    pp, why_pp = choose_pore_pressure(scn, scene.drained is not None and bool(scene.drained.any()))
    return {"phases": phases, "phases_reason": why_ph, "pore_pressure": pp, "pore_pressure_reason": why_pp}


def prepare(scn: Scenario, scene: Scene):
    """Physics, Numerics and Particles of a scenario (the solver's inputs)."""
    dim = scn.scenario.dimension
    mat = scn.material
    r = scn.release
    n = 1.0 - r.solid_fraction
    rho = r.solid_fraction * mat.rho_s + n * mat.rho_w
    saturated = mat.saturated if mat.saturated is not None else (n > 0 and mat.rho_w > 0)
    rho_b = rho - mat.rho_w if saturated else rho
    lp = scn.model.rheology
    law = LAWS[lp.law]
    params = RHEOLOGY.pack(lp, rho, rho_b, mat.g)
    choice = _model_choice(scn, scene)
    pp = scn.model.pore_pressure
    c_v = c_v_of(scn, None)
    alpha = (1 + pp.nu) / (3 * (1 - pp.nu))
    E_m = pp.k_v / alpha if pp.k_v is not None else 0.0
    scheme = {"ftcs": 0, "theta": 1, "cn": 1, "auto": 2}[pp.scheme]
    phys = Physics(g=mat.g, rho=rho, rho_b=rho_b, rho_w=mat.rho_w, law_id=law.law_id, law_params=params,
                   curvature=scn.model.curvature, pore_model=choice["pore_pressure"], c_v=c_v, E_m=E_m,
                   nz=pp.nz, fd_scheme=scheme, fd_theta=pp.theta, drained=scene.drained,
                   fd_init=INIT_PROFILES[pp.initial_profile])
    res = scn.numerics.resolved(dim)
    nm = scn.numerics
    num = Numerics(dim=dim, kernel_id=KERNELS[nm.kernel], integrator=res["integrator"], cfl=res["cfl"],
                   alpha=nm.artificial_viscosity, velocity_mixing=nm.velocity_mixing, shepard=nm.height == "shepard", smoothing=nm.smoothing,
                   stop_ke_fraction=nm.stop_ke_fraction, max_steps=nm.max_steps,
                   time_step=nm.time_step, stop_rule=nm.stop_rule, neighbour_skin=nm.neighbour_skin,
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
    P = Particles(x=scene.x.copy(), v=np.zeros((N, 2)), M=scene.M.copy(), H=scene.H0.copy(),
                  hsm=np.full(N, hsm0), pb=pb, active=np.ones(N, np.bool_))
    return phys, num, P, choice


def _prepare_two_phase(scn, scene, phys, num, choice, lp, law, hsm0):
    """Solid and fluid node sets on the release lattice; per-phase laws and the drag law."""
    mat = scn.material
    r = scn.release
    n = 1.0 - r.solid_fraction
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
    phys.n0 = n
    drag = scn.model.interaction
    phys.drag_law = DRAG[drag.law].law_id
    phys.drag_params = DRAG.pack(drag, mat.rho_s, mat.rho_w, mat.g)
    Ns = scene.n
    area = scene.M / scene.H0
    Hs = (1.0 - n) * scene.H0
    Hw = n * scene.H0 + r.fluid_depth / cos
    x = np.concatenate((scene.x, scene.x))
    M = np.concatenate((area * Hs, area * Hw))
    H = np.concatenate((Hs, Hw))
    phase = np.concatenate((np.zeros(Ns, np.int8), np.ones(Ns, np.int8)))
    pb = np.zeros(2 * Ns)
    if choice["pore_pressure"] != "none":
        pb[:Ns] = r.p_rel * phys.rho_b * mat.g * cos * scene.h0
    hsm = np.full(2 * Ns, hsm0)
    P = Particles(x=x, v=np.zeros((2 * Ns, 2)), M=M, H=H, hsm=hsm, pb=pb,
                  active=np.ones(2 * Ns, np.bool_), phase=phase)
    return phys, num, P, choice


def simulate_scenario(scn: Scenario, base_dir=None, progress=None, sink=None):
    """Run a scenario in memory: returns (scene, recorder, result, choice).

    ``sink``: where the grids and 1D node profiles of every output time go as they are made
    (``engine.io.SnapshotWriter`` streams them to ``snapshots.nc``,
    ``engine.outputs.CollectingSink`` keeps them); None keeps none of them.
    """
    scene = build_scene(scn, base_dir)
    phys, num, P, choice = prepare(scn, scene)
    rec = Recorder(scene.terrain, scn.scenario.dimension, num.kernel_id, scene.origin,
                   scn.report.front_threshold, phys.rho_b, scn.terrain.kind is not None,
                   kernel_scale=num.kernel_scale, sink=sink,
                   smoothing_factor=scn.numerics.smoothing_factor)
    end = scn.scenario.end_time

    def _prog(t, info):
        if progress is not None:
            progress(min(t / end, 1.0), t, info)

    ero = make_entrainment(scn, scene)
    rec.erosion = ero
    res = simulate(P, scene.terrain, scene.walls, phys, num, end, scn.scenario.output_interval,
                   on_output=rec, progress=_prog, erosion=ero)
    return scene, rec, res, choice


def make_entrainment(scn: Scenario, scene: Scene):
    """The entrainment step of the scenario, or None (no law, or no erodible zone)."""
    from engine.erosion import Entrainment

    law = EROSION[scn.model.erosion.law]
    if law.name == "none" or scene.erodible is None:
        return None
    p = EROSION.pack(scn.model.erosion, scn.material.rho_s, scn.material.rho_w, scn.material.g)
    n_bed = 1.0 - scn.release.solid_fraction
    return Entrainment(scene.terrain, scene.erodible, law.law_id, p, bed_porosity=n_bed)


def summary_of(scn: Scenario, scene: Scene, rec: Recorder, res, choice: dict) -> dict:
    runout, fx = rec.runout()
    P = res.particles
    # every node from the start (two phases: solid, pore water and free water alike)
    v0 = res.volume_initial if res.volume_initial > 0 else float(scene.M.sum())
    vf = float(P.M[P.active].sum())
    ero = getattr(rec, "erosion", None)
    v_er = ero.volume_eroded if ero is not None else 0.0
    err = (vf + res.volume_left_domain - v0 - v_er) / v0
    front = [{"t": r["t"], "x": r["front_distance"], "speed": r["front_speed"]} for r in rec.rows]
    out = {
        "name": scn.scenario.name,
        "runout_m": runout,
        "front_x_max": float(np.nanmax([r["front_x"] for r in rec.rows])) if rec.rows else float("nan"),
        "max_depth_m": float(rec.max_depth.max()),
        "max_speed_ms": float(rec.max_speed.max()),
        "volume_initial_m3": v0,
        "volume_final_m3": vf,
        "volume_left_domain_m3": res.volume_left_domain,
        "volume_eroded_m3": v_er,
        "volume_units": "m3" if scn.scenario.dimension == 2 else "m3 per m width",
        "mass_balance_error": err,
        "n_particles": int(P.n),
        "n_steps": int(res.n_steps),
        "n_rhs_evaluations": int(res.n_rhs),
        "wall_s": res.wall_s,
        "sim_time_s": res.t,
        "stopped_at_s": res.stopped_at_s,
        "stop_reason": res.stop_reason,
        "stop_reason_text": STOP_REASONS[res.stop_reason],
        "numerics": {"time_step": scn.numerics.time_step, "stop_rule": scn.numerics.stop_rule,
                     "stop_ke_fraction": scn.numerics.stop_ke_fraction,
                     "cfl": scn.numerics.resolved(scn.scenario.dimension)["cfl"],
                     "neighbour_list_builds": int(res.n_neighbour_builds), "threads": int(res.threads)},
        "runout_origin": list(map(float, scene.origin)),
        "spacing_m": scene.spacing,
        "model": {**choice, "rheology": scn.model.rheology.law, "integrator": prepare_integrator(scn),
                  "dimension": scn.scenario.dimension},
        "front": front,
        "warnings": list(getattr(scene, "warnings", [])) + _run_warnings(res, v0),
        "volume_left_by_edge": res.losses,
        "basal_stress": basal_stress(scn, choice["phases"])[1],
        "front_threshold_m": scn.report.front_threshold,
    }
    if P.phase is not None:
        out["phases"] = {}
        for name, ph in (("solid", 0), ("fluid", 1)):
            ro, fxp = rec.runout(f"{name}_depth")
            p0 = res.volume_initial_phase[ph]
            pf = float(P.M[P.active & (P.phase == ph)].sum())
            p_left = res.volume_left_phase[ph]
            p_er = ero.volume_added_phase[ph] if ero is not None else 0.0
            out["phases"][name] = {
                "runout_m": ro,
                "front_x_max": float(np.nanmax([r[f"{name}_front_x"] for r in rec.rows])),
                "volume_m3": pf,
                "volume_final_m3": pf,
                "volume_initial_m3": p0,
                "volume_left_domain_m3": p_left,
                "volume_entrained_m3": p_er,
                "mass_balance_error": (pf + p_left - p0 - p_er) / p0 if p0 > 0 else 0.0,
                "front": [{"t": r["t"], "x": r[f"{name}_front_distance"]} for r in rec.rows],
            }
    return _clean(out)


def scores_of(scene: Scene, rec: Recorder) -> dict:
    """``scores.json`` of a run against the scene's observed event (engine/scores.py)."""
    from engine.scores import score

    ter = scene.terrain
    xs, ys = ter.cell_centres()
    valid = ~ter.nodata_mask if ter.nodata_mask is not None else np.ones(ter.z.shape, bool)
    deposit = rec.last.get("depth", np.zeros(ter.z.shape))
    return _clean(score(rec.max_depth, deposit, xs, ys, ter.dx * ter.dy, valid, scene.observed))


def score_output(out_dir: Path | str, observed, base_dir: Path | str | None = None,
                 dest: Path | str | None = None) -> dict:
    """Score an existing run's output folder against ``observed`` (an ``ObservedSection``,
    paths relative to ``base_dir``) as a run with ``[observed]`` does; writes ``scores.json``
    (into ``out_dir`` unless ``dest`` names a file) atomically and returns the scores."""
    from engine import gis
    from engine.scores import score

    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise ScenarioError(f"no such folder: {out_dir}", field="OUT_DIR")
    peak, ter = gis.read_output_grid(out_dir / "max_depth.tif", "OUT_DIR")
    deposit, _ = gis.read_output_grid(out_dir / "deposit_depth.tif", "OUT_DIR")
    thr = 0.01
    if (out_dir / "summary.json").is_file():
        try:
            thr = float(json.loads((out_dir / "summary.json").read_text()).get("front_threshold_m") or thr)
        except (ValueError, TypeError):
            pass
    base = Path(base_dir) if base_dir is not None else None
    warnings: list[str] = []
    ob = gis.observed_on_grid(observed, ter, lambda p: Path(p) if base is None or Path(p).is_absolute() else base / p,
                              thr, warnings)
    xs, ys = ter.cell_centres()
    valid = np.isfinite(peak)
    sc = _clean(score(peak, deposit, xs, ys, ter.dx * ter.dy, valid, ob))
    if warnings:
        sc["warnings"] = warnings
    target = Path(dest) if dest is not None else out_dir / "scores.json"
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.write_text(json.dumps(sc, indent=2))
    os.replace(tmp, target)
    return sc


def _run_warnings(res, v0: float) -> list[str]:
    """What a run lost or left undone, one sentence each (summary.json and stderr)."""
    out = []
    for loss in res.losses:
        where = "through a nodata hole of" if loss["edge"] == "nodata" else f"through the {loss['edge']} edge of"
        out.append(f"{loss['volume_m3']:.4g} m3 ({100 * loss['volume_m3'] / v0:.3g} % of the initial volume) left "
                   f"{where} the DTM: {loss['nodes']} nodes removed")
    if res.stop_reason == "end_time":
        out.append(f"the run ended at end_time = {res.t:g} s before the flow came to rest (the stop criterion "
                   "was not met): the deposit and runout may not be final")
    elif res.stop_reason == "max_steps":
        out.append(f"the run ended at numerics.max_steps ({res.n_steps} steps) at t = {res.t:g} s")
    elif res.stop_reason == "all_left":
        out.append("every node left the DTM")
    return out


def prepare_integrator(scn):
    return scn.numerics.resolved(scn.scenario.dimension)["integrator"]


def _clean(o):
    if isinstance(o, float):
        return None if not math.isfinite(o) else o
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.generic):
        return _clean(o.item())
    return o


def write_outputs(folder: Path, scn: Scenario, scene: Scene, rec: Recorder, summary: dict) -> None:
    """The end-of-run products (rasters, time series, quicklook, summary) into ``folder``;
    ``snapshots.nc`` is not among them: it is streamed during the run (see ``run``)."""
    ter = scene.terrain
    nod = np.nan
    wet_max = rec.max_depth > 0
    dep = rec.last.get("depth", np.zeros(ter.z.shape))
    io.write_geotiff(folder / "max_depth.tif", rec.max_depth, ter, description="maximum flow depth (m)")
    io.write_geotiff(folder / "deposit_depth.tif", dep, ter, description="final deposit depth (m)")
    io.write_geotiff(folder / "max_speed.tif", rec.max_speed, ter, description="maximum speed (m/s)")
    io.write_geotiff(folder / "max_pore_pressure.tif", np.where(wet_max & np.isfinite(rec.max_pb), rec.max_pb, nod),
                     ter, description="maximum basal excess pore pressure (Pa)")
    fin = rec.last.get("basal_excess_pore_pressure", np.zeros(ter.z.shape))
    io.write_geotiff(folder / "final_pore_pressure.tif", np.where(dep > 1e-4, fin, nod), ter,
                     description="final basal excess pore pressure (Pa)")
    io.write_geotiff(folder / "max_p_rel.tif", np.where(wet_max & np.isfinite(rec.max_prel), rec.max_prel, nod),
                     ter, description="maximum relative basal excess pore pressure (-)")
    fin_rel = rec.last.get("p_rel", np.zeros(ter.z.shape))
    io.write_geotiff(folder / "final_p_rel.tif", np.where(dep > 1e-4, fin_rel, nod), ter,
                     description="final relative basal excess pore pressure (-)")
    ero = getattr(rec, "erosion", None)
    ero_grid = ero.erosion_depth() if ero is not None else np.zeros(ter.z.shape)
    io.write_geotiff(folder / "erosion_depth.tif", ero_grid, ter, description="erosion depth normal to the bed (m)")
    if "solid_depth" in rec.last:
        io.write_geotiff(folder / "solid_depth.tif", rec.last["solid_depth"], ter, description="final solid depth (m)")
        io.write_geotiff(folder / "fluid_depth.tif", rec.last["fluid_depth"], ter, description="final fluid depth (m)")
        io.write_geotiff(folder / "porosity.tif", rec.last["porosity"], ter, description="final porosity (-)")
    with open(folder / "timeseries.csv", "w", newline="") as f:
        cols = list(rec.rows[0].keys())
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rec.rows:
            w.writerow(r)
    ft = [r["t"] for r in rec.rows]
    fx = [r["front_distance"] for r in rec.rows]
    extra = None
    if "phases" in summary:
        extra = {f"{k} front": ([r["t"] for r in rec.rows], [r[f"{k}_front_distance"] for r in rec.rows])
                 for k in ("solid", "fluid")}
    if scn.report.quicklook:
        io.write_quicklook(folder / "quicklook.png", ter, dep, ft, fx,
                           f"{scn.scenario.name}: deposit, runout {summary['runout_m'] or 0:.1f} m", extra)
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))


def run(scn: Scenario, base_dir: Path | str | None, out_dir: Path | str, progress=None) -> dict:
    """Simulate and write all products into ``out_dir`` atomically; returns the summary.

    The products are made in a temporary sibling folder that exists from the start of the run
    (``snapshots.nc`` is streamed into it frame by frame while the solver runs, unless
    ``report.snapshots = false``), renamed to ``out_dir`` at the end and removed on any failure.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise ScenarioError(f"output folder {out_dir} exists and is not empty", field="out")
    t0 = time.perf_counter()
    made = [d for d in (out_dir.parent, *out_dir.parent.parents) if not d.exists()]  # innermost first
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    # made by mkdir, not mkdtemp (0700): the output folder follows the user's umask like any file
    tmp = out_dir.parent / f".{out_dir.name}.{uuid.uuid4().hex[:12]}"
    tmp.mkdir()
    sink = None
    try:
        if scn.report.snapshots:
            sink = io.SnapshotWriter(tmp / "snapshots.nc")
        scene, rec, res, choice = simulate_scenario(scn, base_dir, progress, sink=sink)
        if sink is not None:
            sink.close(fallback=rec.last)
        summary = summary_of(scn, scene, rec, res, choice)
        summary["wall_s"] = time.perf_counter() - t0
        if scene.observed is not None:
            summary["scores"] = scores_of(scene, rec)
            (tmp / "scores.json").write_text(json.dumps(summary["scores"], indent=2))
        write_outputs(tmp, scn, scene, rec, summary)
        if out_dir.exists():
            out_dir.rmdir()
        os.replace(tmp, out_dir)
    except BaseException:
        if sink is not None:
            try:
                sink.close()
            except Exception:  # noqa: BLE001 - the run's own error is the one to report
                pass
        shutil.rmtree(tmp, ignore_errors=True)
        for d in made:  # the folders this run created, if still empty
            try:
                d.rmdir()
            except OSError:
                break
        raise
    return summary
