"""The one entry point every front end uses: ``inspect`` and ``run`` a scenario.

``run(scn, base_dir, out_dir, progress)`` builds the scene, chooses the model, simulates
and writes every output file into ``out_dir`` atomically (a temporary sibling folder,
renamed at the end), so a failed or refused run leaves nothing half-written.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from pathlib import Path

import numpy as np

from engine import io
from engine.assemble import (  # noqa: F401 - the assembly's names, as the entry module gives them
    basal_stress,
    drag_conductivity,
    make_entrainment,
    model_choice,
    prepare,
    prepare_integrator,
)
from engine.config import Scenario, c_v_of, canonical_json, load_scenario  # noqa: F401 - re-export
from engine.errors import ScenarioError
from engine.outputs import Recorder
from engine.products import (  # noqa: F401 - the products' names, as the entry module gives them
    INTENSITY_PRODUCTS,
    OBSERVED_PRODUCTS,
    PATH_PRODUCTS,
    PRODUCTS,
    clean_json,
    scores_of,
    summary_of,
    write_outputs,
)
from engine.scene import build_scene
from engine.solver import Cancelled, simulate

__all__ = ["Cancelled", "inspect", "run", "prepare", "load_scenario", "canonical_json", "simulate_scenario",
           "raster_header"]

raster_header = io.raster_header  # a raster's size, bands and blocks from its header (limits before reading)


def inspect(scn: Scenario, base_dir: Path | str | None = None,
            particle_limit: tuple[int, str] | None = None, feature_limit: tuple[int, str] | None = None,
            vertex_limit: tuple[int, str] | None = None) -> dict:
    """Validate the scenario's rasters and geometry without running; counts for limits.
    ``particle_limit`` = (count, name): refused before the particles are made (``build_scene``);
    ``feature_limit``, ``vertex_limit``: every vector file's features and vertices, from its
    header before a geometry is read (``gis.check_vector_sizes``)."""
    if feature_limit is not None or vertex_limit is not None:
        from engine.gis import check_vector_sizes

        check_vector_sizes(scn, base_dir, feature_limit, vertex_limit)
    scene = build_scene(scn, base_dir, particle_limit=particle_limit)
    model = model_choice(scn, scene)
    saturated, stress = basal_stress(scn, model["phases"])
    return {"n_particles": int(scene.n), "n_cells": int(scene.terrain.z.size), "crs": scene.terrain.crs,
            "dimension": scn.scenario.dimension, "spacing_m": scene.spacing,
            "volume_m3": float(scene.vol.sum()), "model": model,
            "material": {"saturated": saturated, "basal_stress": stress}, "warnings": list(scene.warnings),
            **({"observed": observed_footprints(scene.observed)} if scene.observed is not None else {})}


def observed_footprints(ob) -> dict:
    """What an observed event is scored on: the two footprints and their thresholds."""
    out = {"source": ob.source, "simulated": ob.which, "simulated_threshold_m": ob.simulated_threshold}
    if ob.observed_threshold is not None:
        out |= {"observed_threshold_m": ob.observed_threshold, "observed_threshold_from": ob.observed_threshold_from}
    return out


def footprints_text(fp: dict) -> str:
    """One line: which footprints are compared, at which thresholds."""
    obs = (f"depth > {fp['observed_threshold_m']:g} m (from {fp['observed_threshold_from']})"
           if "observed_threshold_m" in fp else "inside the polygons")
    return (f"observed footprint: {fp['source']}, {obs}; simulated footprint: {fp['simulated']} > "
            f"{fp['simulated_threshold_m']:g} m")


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
    rec.join()
    return scene, rec, res, choice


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
    sc = clean_json(score(peak, deposit, xs, ys, ter.dx * ter.dy, valid, ob))
    if warnings:
        sc["warnings"] = warnings
    target = Path(dest) if dest is not None else out_dir / "scores.json"
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.write_text(json.dumps(sc, indent=2))
    os.replace(tmp, target)
    return sc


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
