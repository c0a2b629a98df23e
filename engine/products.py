"""What a run writes: ``summary.json`` (with its warnings and volumes), ``scores.json`` where
an observed event is given, and the products of ``PRODUCTS`` (the rasters through
``engine.io.write_cog``, the time series, the quick look). ``engine/api.py`` is the entry point
that calls it."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from engine import io
from engine.assemble import basal_stress, mixture_density, prepare_integrator
from engine.config import Scenario
from engine.outputs import Recorder
from engine.product_names import (  # noqa: F401 - the names of what this writes
    INTENSITY_PRODUCTS,
    OBSERVED_PRODUCTS,
    PATH_PRODUCTS,
    PRODUCTS,
    run_products_of,
)
from engine.scene import Scene
from engine.solver import STOP_REASONS


def summary_of(scn: Scenario, scene: Scene, rec: Recorder, res, choice: dict) -> dict:
    runout, fx = rec.runout()
    P = res.particles
    # every node from the start (two phases: solid, pore water and free water alike)
    v0 = res.volume_initial if res.volume_initial > 0 else float(scene.vol.sum())
    vf = float(P.vol[P.active].sum())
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
        "max_pressure_kpa": float(peak_pressure(scn, rec).max()),
        "pressure_density_kg_m3": dict(zip(("value", "is"), pressure_density(scn, P.phase is not None),
                                           strict=True)),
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
        "numerics": {"time_step": scn.numerics.resolved(scn.scenario.dimension)["time_step"],
                     "stop_rule": scn.numerics.stop_rule,
                     "stop_ke_fraction": scn.numerics.stop_ke_fraction,
                     "cfl": scn.numerics.resolved(scn.scenario.dimension)["cfl"],
                     "neighbour_list_builds": int(res.n_neighbour_builds), "threads": int(res.threads)},
        "runout_origin": list(map(float, scene.origin)),
        "spacing_m": scene.spacing,
        "model": {**choice, "rheology": scn.model.rheology.law, "integrator": prepare_integrator(scn),
                  "dimension": scn.scenario.dimension},
        "front": front,
        "warnings": list(getattr(scene, "warnings", [])) + _run_warnings(res, v0, scn.numerics.stop_ke_fraction),
        "volume_left_by_edge": res.losses,
        "basal_stress": basal_stress(scn, choice["phases"])[1],
        "front_threshold_m": scn.report.front_threshold,
        "runout_m_is": "the straight-line distance (m) from runout_origin to the farthest deposited cell (deposit "
                       "depth >= front_threshold); the runout along report.path is path.runout_m",
    }
    if scene.path is not None:
        p = path_measure(scn, scene, rec)[0]
        out["path"] = {"file": str(scn.report.path if isinstance(scn.report.path, str) else scn.report.path.file), **p}
    if scene.zones is not None:
        out["zones"] = {"file": str(scn.report.zones), **zones_report(scn, scene, rec)}
    if P.phase is not None:
        out["phases"] = {}
        for name, ph in (("solid", 0), ("fluid", 1)):
            ro, fxp = rec.runout(f"{name}_depth")
            p0 = res.volume_initial_phase[ph]
            pf = float(P.vol[P.active & (P.phase == ph)].sum())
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
    return clean_json(out)


def zones_report(scn: Scenario, scene: Scene, rec: Recorder) -> dict:
    """``summary.json``'s ``zones`` (``report.zones``): for every zone id of the zone raster (on
    the DTM grid, ``engine.gis.zone_id_grid``) and for ``outside`` (id 0, nodata, and the DTM's
    own nodata cells), what the run left there:

    * ``deposit_volume_m3``: the final deposit, sum over the zone's cells of the vertical depth
      H = h / cos(theta) (h the normal depth of ``deposit_depth.tif``, the gridding of
      ``engine.gridding``) times the plan cell area dx dy; the zones and ``outside`` add up to
      the raster's volume, which equals the nodes' volume to the gridding's cell quadrature;
      two phases add ``solid_deposit_volume_m3`` (the solid nodes' depth alone);
    * ``release_volume_m3``: the volume of the released nodes whose nearest cell is in the zone
      (the zones and ``outside`` add up to ``volume_initial_m3`` of a run without free water);
    * ``max_speed_ms``: the largest peak speed of ``max_speed.tif`` over the zone's cells (0
      where the flow never reached it);
    * ``area_reached_m2``: the plan area of the zone's cells whose peak depth exceeded
      ``report.front_threshold`` (the affected area, ``max_depth.tif``);
    * ``area_m2``: the zone's plan area on the DTM grid."""
    ter = scene.terrain
    ids = scene.zones.copy()
    if ter.nodata_mask is not None:
        ids[ter.nodata_mask] = 0
    cell = float(ter.dx * ter.dy)
    cos = rec.gridder.cos_grid
    dep = rec.last.get("depth", np.zeros(ter.z.shape))
    vol_dep = dep / cos * cell
    solid = rec.last.get("solid_depth")
    vol_solid = solid / cos * cell if solid is not None else None
    reached = rec.max_depth > scn.report.front_threshold
    ix, iy = ter.nearest_cell(scene.x)
    node_zone = ids[iy, ix]

    def one(m: np.ndarray, nodes: np.ndarray) -> dict:
        d = {"deposit_volume_m3": float(vol_dep[m].sum()),
             "release_volume_m3": float(scene.vol[nodes].sum()),
             "max_speed_ms": float(rec.max_speed[m].max()) if m.any() else 0.0,
             "area_reached_m2": float(np.count_nonzero(reached & m) * cell),
             "area_m2": float(np.count_nonzero(m) * cell)}
        if vol_solid is not None:
            d["solid_deposit_volume_m3"] = float(vol_solid[m].sum())
        return d

    by_id = {str(int(k)): one(ids == k, node_zone == k) for k in np.unique(ids) if k > 0}
    return {"by_id": by_id, "outside": one(ids == 0, node_zone == 0),
            "deposit_volume_m3": float(vol_dep.sum()),
            "is": "per zone id of report.zones (and outside: id 0 or nodata): deposit_volume_m3, the final deposit "
                  "(vertical depth h / cos(theta) x plan cell area); release_volume_m3, the released nodes' volume; "
                  "max_speed_ms, the peak speed there; area_reached_m2, the cells whose peak depth exceeded "
                  "front_threshold"}


# the peak grids along report.path: name -> (Recorder attribute, unit in profile.csv's columns, label)
PATH_PEAKS = {"max_depth": ("max_depth", "m", "peak flow depth (m)"),
              "max_speed": ("max_speed", "ms", "peak speed (m/s)"),
              "max_pressure": ("max_pressure", "kPa", "peak pressure (kPa)")}


def pressure_density(scn: Scenario, two_phase: bool) -> tuple[float, str]:
    """The density (kg/m3) of ``peak_pressure`` and what it is: one phase, the flowing column's
    (``engine.assemble.mixture_density``, one constant per run); two phases, rho_s, the larger
    of the two densities, so that the pressure is then an upper bound."""
    if two_phase:
        return float(scn.material.rho_s), "rho_s (two phases: an upper bound of the mixture's rho v^2)"
    return mixture_density(scn), "the flowing column's density (one phase: exact)"


def peak_pressure(scn: Scenario, rec: Recorder) -> np.ndarray:
    """Peak pressure p = rho v^2 (kPa) per cell. Where the recorder keeps a gridded peak
    (``rec.max_pressure``, kPa) that one; otherwise derived from the peak speed grid: with one
    density rho per run (one phase), max_t(rho v(t)^2) = rho (max_t v(t))^2 exactly, so
    rho * max_speed^2 / 1000 is the peak over every time step like max_speed.tif (0 where the
    flow never reached report.front_threshold, as max_speed). Two phases: the solid and fluid
    nodes share one speed grid and rho_s, the larger density, is used, which makes it an upper
    bound (``pressure_density``)."""
    own = getattr(rec, "max_pressure", None)
    if own is not None:
        return own
    rho, _ = pressure_density(scn, "solid_depth" in rec.last)
    return rho * rec.max_speed ** 2 / 1000.0


def intensity_classes(spec, max_depth: np.ndarray, max_speed: np.ndarray, max_pressure_kpa: np.ndarray,
                      reached: np.ndarray) -> np.ndarray:
    """The intensity class of every cell (``report.intensity``, an ``IntensitySection``):
    0 not reached, else 1 low, 2 medium, 3 high. by = 'pressure': 1 below spec.pressure[0], 2 from
    it to below spec.pressure[1], 3 from spec.pressure[1] up. by = 'depth_speed': the higher of the
    class of max_depth against spec.depth and of max_depth * max_speed against spec.depth_speed
    (each class counted the same way, the upper threshold belonging to the higher class)."""
    def cls(v, th):
        return 1 + (v >= th[0]).astype(np.uint8) + (v >= th[1]).astype(np.uint8)

    if spec.by == "pressure":
        c = cls(max_pressure_kpa, spec.pressure)
    else:
        c = np.maximum(cls(max_depth, spec.depth), cls(max_depth * max_speed, spec.depth_speed))
    return np.where(reached, c, 0).astype(np.uint8)


def peak_grids(scn: Scenario, rec: Recorder) -> dict:
    """The peak grids by PATH_PEAKS name (max_pressure derived where the recorder has none)."""
    peaks = {k: getattr(rec, a) for k, (a, _, _) in PATH_PEAKS.items() if getattr(rec, a, None) is not None}
    peaks.setdefault("max_pressure", peak_pressure(scn, rec))
    return peaks


def path_measure(scn: Scenario, scene: Scene, rec: Recorder) -> tuple[dict, dict]:
    """``engine.scores.along_path`` of the run along ``report.path``: the peak depth, speed and
    pressure."""
    from engine.scores import along_path

    ter = scene.terrain
    valid = ~ter.nodata_mask if ter.nodata_mask is not None else np.ones(ter.z.shape, bool)
    peaks = peak_grids(scn, rec)
    return along_path(scene.path, scn.report.path_buffer, ter, rec.max_depth, scene.release_grid, valid,
                      scn.report.front_threshold, peaks)


def write_profile(folder: Path, scn: Scenario, scene: Scene, rec: Recorder) -> None:
    """``profile.csv`` (a row per station along report.path) and, with report.quicklook,
    ``profile.png``."""
    summ, prof = path_measure(scn, scene, rec)
    names = [k for k in PATH_PEAKS if f"{k}_max" in prof]
    cols = ["s_m", "x", "y", "z_m", "cells"]
    head = cols + [f"{k}_{w}_{PATH_PEAKS[k][1]}" for k in names for w in ("max", "mean")]
    data = [prof[c] for c in cols] + [prof[f"{k}_{w}"] for k in names for w in ("max", "mean")]
    with open(folder / "profile.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(head)
        for row in zip(*data, strict=True):
            w.writerow([("" if not math.isfinite(float(v)) else f"{float(v):.6g}") for v in row])
    if scn.report.quicklook:
        io.write_profile_png(folder / "profile.png", prof, summ, {k: PATH_PEAKS[k][2] for k in names},
                             f"{scn.scenario.name}: along report.path")


def scores_of(scene: Scene, rec: Recorder) -> dict:
    """``scores.json`` of a run against the scene's observed event (engine/scores.py)."""
    from engine.scores import score

    ter = scene.terrain
    xs, ys = ter.cell_centres()
    valid = ~ter.nodata_mask if ter.nodata_mask is not None else np.ones(ter.z.shape, bool)
    deposit = rec.last.get("depth", np.zeros(ter.z.shape))
    return clean_json(score(rec.max_depth, deposit, xs, ys, ter.dx * ter.dy, valid, scene.observed))


def _run_warnings(res, v0: float, stop_ke_fraction: float = 0.01) -> list[str]:
    """What a run lost or left undone, one sentence each (summary.json and stderr); a run told to
    run to end_time (``numerics.stop_ke_fraction = 0``) is not warned for reaching it."""
    out = []
    for loss in res.losses:
        where = "through a nodata hole of" if loss["edge"] == "nodata" else f"through the {loss['edge']} edge of"
        out.append(f"{loss['volume_m3']:.4g} m3 ({100 * loss['volume_m3'] / v0:.3g} % of the initial volume) left "
                   f"{where} the DTM: {loss['nodes']} nodes removed")
    if res.stop_reason == "end_time" and stop_ke_fraction > 0:
        out.append(f"the run ended at end_time = {res.t:g} s before the flow came to rest (the stop criterion "
                   "was not met): the deposit and runout may not be final")
    elif res.stop_reason == "max_steps":
        out.append(f"the run ended at numerics.max_steps ({res.n_steps} steps) at t = {res.t:g} s")
    elif res.stop_reason == "all_left":
        out.append("every node left the DTM")
    return out


def clean_json(o):
    if isinstance(o, float):
        return None if not math.isfinite(o) else o
    if isinstance(o, dict):
        return {k: clean_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean_json(v) for v in o]
    if isinstance(o, np.generic):
        return clean_json(o.item())
    return o


def write_outputs(folder: Path, scn: Scenario, scene: Scene, rec: Recorder, summary: dict) -> None:
    """The end-of-run products (rasters, time series, quicklook, summary) into ``folder``;
    ``snapshots.nc`` is not among them: it is streamed during the run (see ``run``)."""
    ter = scene.terrain
    nod = np.nan
    wet_max = rec.max_depth > 0
    dep = rec.last.get("depth", np.zeros(ter.z.shape))
    # nodata outside the DTM's valid cells: what scores and GIS count is the DTM's domain
    hole = ter.nodata_mask if ter.nodata_mask is not None else np.zeros(ter.z.shape, bool)
    io.write_geotiff(folder / "max_depth.tif", np.where(hole, nod, rec.max_depth), ter,
                     description="maximum flow depth (m)", units="m")
    io.write_geotiff(folder / "deposit_depth.tif", np.where(hole, nod, dep), ter, description="final deposit depth (m)", units="m")
    io.write_geotiff(folder / "max_speed.tif", np.where(hole, nod, rec.max_speed), ter, description="maximum speed (m/s)", units="m s-1")
    p_max = peak_pressure(scn, rec)
    io.write_geotiff(folder / "max_pressure.tif", np.where(hole, nod, p_max), ter,
                     description=f"maximum pressure rho v^2 (kPa), rho = "
                                 f"{pressure_density(scn, 'solid_depth' in rec.last)[0]:g} kg/m3", units="kPa")
    classes = None
    if scn.report.intensity is not None:  # 2D only (engine.config refuses it in 1D)
        from engine.maps import INTENSITY_COLORMAP

        reached = rec.max_depth > scn.report.front_threshold
        classes = intensity_classes(scn.report.intensity, rec.max_depth, rec.max_speed, p_max, reached)
        io.write_geotiff(folder / "intensity.tif", np.where(hole, nod, classes), ter,
                         description=f"intensity class by {scn.report.intensity.by} (0 not reached, 1 low, "
                                     "2 medium, 3 high)", colormap=INTENSITY_COLORMAP)
    ero = getattr(rec, "erosion", None)
    writes = set(run_products_of(summary["model"]["pore_pressure"] != "none", ero is not None))
    if "max_pore_pressure.tif" in writes:
        io.write_geotiff(folder / "max_pore_pressure.tif", np.where(wet_max & np.isfinite(rec.max_pb), rec.max_pb, nod),
                         ter, description="maximum basal excess pore pressure (Pa)", units="Pa")
        fin = rec.last.get("basal_excess_pore_pressure", np.zeros(ter.z.shape))
        io.write_geotiff(folder / "final_pore_pressure.tif", np.where(dep > 1e-4, fin, nod), ter,
                         description="final basal excess pore pressure (Pa)", units="Pa")
        io.write_geotiff(folder / "max_p_rel.tif", np.where(wet_max & np.isfinite(rec.max_p_rel), rec.max_p_rel, nod),
                         ter, description="maximum relative basal excess pore pressure (-)", units="1")
        fin_rel = rec.last.get("p_rel", np.zeros(ter.z.shape))
        io.write_geotiff(folder / "final_p_rel.tif", np.where(dep > 1e-4, fin_rel, nod), ter,
                         description="final relative basal excess pore pressure (-)", units="1")
    if "erosion_depth.tif" in writes:
        io.write_geotiff(folder / "erosion_depth.tif", ero.erosion_depth(), ter,
                         description="erosion depth normal to the bed (m)", units="m")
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
        if ter.z.shape[0] > 1:
            from engine.maps import write_quicklook_map

            write_quicklook_map(folder / "quicklook.png", scn, scene, rec, p_max, classes, (ft, fx), extra, summary)
        else:
            from engine.maps import write_quicklook_profile

            write_quicklook_profile(folder / "quicklook.png", ter, dep, ft, fx,
                                    f"{scn.scenario.name}: deposit, runout {summary['runout_m'] or 0:.1f} m", extra)
    if scene.path is not None:
        write_profile(folder, scn, scene, rec)
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
