"""The scenario schema, as pydantic models (``runout schema`` prints it as JSON Schema).

The CLI, the REST API and the tests all speak it. Keys may be added, never renamed.
Units are SI, angles in degrees. Every field documents symbol, units, default, range.
``load_scenario`` turns a TOML file or a dict into a validated ``Scenario`` and raises
``ScenarioError`` naming the dotted key on any problem.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from engine.errors import ScenarioError
from engine.law_params import (
    DRAG,
    EROSION,
    RHEOLOGY,
    DragLaw,
    ErosionLaw,
    NoErosionParams,
    RheologyLaw,
    VoellmyParams,
)


class _Strict(BaseModel):
    # inf and NaN are refused in every number of the schema (a +inf thickness failed the run at t = 0)
    model_config = ConfigDict(extra="forbid", populate_by_name=True, allow_inf_nan=False, defer_build=True)


# --------------------------------------------------------------------------- [scenario]
class ScenarioSection(_Strict):
    name: str = Field("scenario", description="Name of the run (free text).")
    end_time: float = Field(..., gt=0.0, le=1.0e5, description="End time of the simulation (s), > 0.")
    output_interval: float = Field(1.0, gt=0.0, description="Interval between outputs (s), > 0, default 1.")
    dimension: Literal[1, 2] = Field(2, description="1: profile along x; 2: plan (x, y).")


# --------------------------------------------------------------------------- [terrain]
class Segment(_Strict):
    length: float = Field(..., gt=0.0, description="Plan length of the flume segment (m).")
    slope_deg: float = Field(..., ge=0.0, lt=80.0, description="Slope of the segment (deg), descending toward +x.")
    width: float = Field(1.0, gt=0.0, description="Width between the side walls (m).")


class TerrainSection(_Strict):
    dtm: str | None = Field(None, description="Raster of terrain elevation (m) in any format GDAL reads (GeoTIFF, ESRI ASCII grid with its .prj, ...), any projected CRS; path relative to the scenario file.")
    kind: Literal["plane", "incline_to_flat", "flume", "channel"] | None = Field(
        None, description="Generated terrain (instead of dtm); descends toward +x, x = 0 at the top.")
    slope_deg: float = Field(30.0, ge=0.0, lt=80.0, description="Slope of the incline (deg).")
    length: float = Field(100.0, gt=0.0, description="Plan length of the incline (m).")
    flat_length: float = Field(100.0, ge=0.0, description="incline_to_flat: plan length of the flat runout (m).")
    transition_radius: float = Field(0.0, ge=0.0, description="incline_to_flat: radius of the circular transition (m); 0 = sharp kink.")
    width: float = Field(10.0, gt=0.0, description="Plan width of the generated terrain (m); 2D only.")
    cell: float = Field(1.0, gt=0.0, description="Cell size of the generated DTM (m).")
    segments: list[Segment] = Field(default_factory=list, description="flume: segments top to bottom, each with side walls.")
    side_walls: bool | None = Field(None, description="Walls along the sides of a generated terrain (default: true for flume).")
    end_walls: bool = Field(False, description="Walls across the top (x = 0) and the bottom end of a generated terrain.")
    margin: float = Field(0.0, ge=0.0, description="Extra flat terrain beyond the bottom end (m).")
    crs: str | None = Field(None, description="CRS ('EPSG:<code>', WKT or PROJJSON) written to the outputs of a generated terrain (its x, y are taken as that CRS's coordinates; default EPSG:32633); given with a dtm, the CRS assigned to a DTM that has none (refused, naming both, where the DTM has another).")
    channel_depth: float = Field(5.0, ge=0.0, description="channel: depth of the V/U channel cut (m).")
    channel_width: float = Field(20.0, gt=0.0, description="channel: width of the channel (m).")

    @field_validator("crs")
    @classmethod
    def _crs_text(cls, v):
        from engine.crs_text import classify

        classify(v)  # EPSG / OGC:CRS84 / WKT / PROJJSON only: never a path or URL (engine/crs_text.py)
        return v

    @model_validator(mode="after")
    def _one(self):
        if (self.dtm is None) == (self.kind is None):
            raise ValueError("terrain.dtm: give exactly one of terrain.dtm (a GeoTIFF) or terrain.kind (generated)")
        if self.kind is not None and self.crs is None:
            self.crs = "EPSG:32633"
        if self.kind == "flume" and not self.segments:
            raise ValueError("terrain.segments: a flume needs at least one segment")
        return self


# --------------------------------------------------------------------------- [release]
class Box(_Strict):
    x: tuple[float, float] = Field(..., description="[x_min, x_max] of the box (m).")
    y: tuple[float, float] = Field((-1.0e9, 1.0e9), description="[y_min, y_max] of the box (m); ignored in 1D.")
    thickness: float = Field(1.0, description="Thickness normal to the bed (m), > 0 (release); depth of bed (erodible).")

    @field_validator("x", "y")
    @classmethod
    def _ordered(cls, v):
        if not v[1] > v[0]:
            raise ValueError("must be [min, max] with max > min")
        return v


class ReleaseBox(Box):
    """A release box, optionally a trapezoid along x (thesis 5.3.4 ii: the Trondheim release)."""

    taper: tuple[float, float] = Field((0.0, 0.0), description="Plan lengths (m) at the upslope (x_min) and downslope (x_max) ends over which the thickness ramps linearly from 0 to release.box.thickness: a trapezoid along x; (0, 0), the default, is the box. Each >= 0, together no longer than the box.")

    @model_validator(mode="after")
    def _taper(self):
        a, b = self.taper
        if not (a >= 0.0 and b >= 0.0):
            raise ValueError("release.box.taper: each length must be >= 0")
        if a + b > self.x[1] - self.x[0] + 1e-12:
            raise ValueError("release.box.taper: the two ramps are longer than the box (x_max - x_min)")
        return self


class VectorSource(_Strict):
    """A vector file with the layer and attribute to read (engine/gis.py)."""

    file: str = Field(..., description="Vector file (Shapefile, GeoPackage, GeoJSON, FlatGeobuf, or one of them zipped); path relative to the scenario file.")
    layer: str | None = Field(None, description="Layer to read (a GeoPackage may hold several).")
    field: str | None = Field(None, description="Attribute holding each feature's value (depth, height, m).")
    value: float | None = Field(None, description="One value for every feature (instead of field).")
    crs: str | None = Field(None, description="CRS of a file that has none (a Shapefile without .prj): 'EPSG:<code>', WKT or PROJJSON.")


class ReleaseSection(_Strict):
    raster: str | None = Field(None, description="Raster of release thickness normal to the bed (m) in any format GDAL reads; any grid, resampled to the DTM.")
    polygon: str | None = Field(None, description="Release polygons: GeoJSON, Shapefile, GeoPackage, FlatGeobuf (or zipped); thickness from release.thickness_field (the attribute named), else release.thickness (which wins over a `thickness` attribute of the file, with a warning naming both), else the file's `thickness` attribute (with a line saying so).")
    thickness: float | None = Field(None, description="Thickness (m, normal to the bed) for a polygon release.")
    thickness_field: str | None = Field(None, description="Attribute of the release polygons holding each one's thickness (m, > 0).")
    layer: str | None = Field(None, description="Layer of release.polygon to read (a GeoPackage may hold several).")
    crs: str | None = Field(None, description="CRS of a release file that has none (a Shapefile without .prj, a GeoJSON in projected coordinates, a raster without CRS): 'EPSG:<code>', WKT or PROJJSON.")
    box: ReleaseBox | None = Field(None, description="A rectangular release {x=[..], y=[..], thickness}, or a trapezoid along x with taper = [upslope, downslope] ramp lengths.")
    solid_fraction: float = Field(0.6, gt=0.0, le=1.0, description="1 - n: volumetric solid fraction (-), 0 < c <= 1.")
    p_rel: float = Field(0.0, ge=0.0, le=1.5, description="Initial excess basal pore pressure / (rho' g h) (-); 1 = liquefied.")
    fluid_depth: float = Field(0.0, ge=0.0, description="Extra free water depth over the release (m); two-phase runs.")
    max_clipped_fraction: float = Field(0.05, ge=0.0, le=1.0, description="Largest fraction of the release's volume (thickness x plan area) that may lie outside the DTM or over its nodata cells: what is left out is warned (area, volume, bounding box), refused above this fraction. Default 0.05.")

    @model_validator(mode="after")
    def _one(self):
        n = sum(v is not None for v in (self.raster, self.polygon, self.box))
        if n != 1:
            raise ValueError("release.box: give exactly one of release.raster, release.polygon or release.box")
        if self.box is not None and not self.box.thickness > 0:
            raise ValueError("release.box.thickness: must be > 0")
        if self.thickness is not None and not self.thickness > 0:
            raise ValueError("release.thickness: must be > 0")
        return self


# --------------------------------------------------------------------------- [zones]
class Wall(_Strict):
    start: tuple[float, float] = Field(..., alias="from", description="Start point of the wall segment (m).")
    end: tuple[float, float] = Field(..., alias="to", description="End point of the wall segment (m).")


class ZonesSection(_Strict):
    permeable: str | VectorSource | list[Box] | float | None = Field(None, description="Where the base drains: a raster (non-zero = permeable), polygons (a vector file: inside drains), boxes, or a number (non-zero: the whole DTM drains).")
    erodible_depth: str | VectorSource | list[Box] | float | None = Field(None, description="Erodible bed depth (m): a raster, polygons (attribute `depth`, or {file, field} / {file, value}), boxes (thickness = depth), or a number >= 0 (uniform over the DTM).")
    walls: list[Wall] | str | VectorSource = Field(default_factory=list, description="Straight wall segments (1D: from[0] is the wall's x), or a vector file of lines (each segment a wall; 2D).")
    obstacles: list[Box] | str | VectorSource = Field(default_factory=list, description="Plates or sills raising the terrain: boxes whose thickness is the height (m), or polygons of a vector file (attribute `height`, or {file, field} / {file, value}; 2D).")


# --------------------------------------------------------------------------- [material]
class MaterialSection(_Strict):
    rho_s: float = Field(2650.0, gt=0.0, description="rho_s: grain density (kg/m3).")
    rho_w: float = Field(1000.0, ge=0.0, description="rho_w: pore fluid density (kg/m3).")
    saturated: bool | None = Field(None, description="Pores filled with fluid (grain contacts carry rho' = rho - rho_w); default: solid_fraction < 1.")
    g: float = Field(9.81, gt=0.0, description="g: gravity (m/s2).")


# --------------------------------------------------------------------------- [model]
class PorePressureSection(_Strict):
    model: Literal["none", "cosine", "fd", "auto"] = Field("auto", description="none | cosine (eq. 4.63) | fd (eq. 4.53) | auto.")
    k_v: float | None = Field(None, gt=0.0, description="k_v: volumetric stiffness (Pa); E_m = k_v / alpha (eq. 2.9-2.10).")
    K: float | None = Field(None, gt=0.0, description="K: hydraulic conductivity (m/s); default from the drag law: Darcy's K, or the K equivalent to Anderson-Jackson's V_T at the release porosity (eq. 3.174); none without a drag law (give K or c_v).")
    c_v: float | None = Field(None, ge=0.0, description="c_v: consolidation coefficient (m2/s) given directly.")
    nu: float = Field(0.5, ge=0.0, lt=1.0, description="Poisson ratio; alpha = (1+nu)/(3(1-nu)), 1 for nu = 0.5.")
    nz: int = Field(20, ge=3, le=400, description="FD points through the depth (SPH-FD), >= 3.")
    scheme: Literal["ftcs", "theta", "cn", "auto"] = Field("auto", description="FD time scheme; auto = FTCS within its bound, else theta.")
    theta: float = Field(0.5, ge=0.5, le=1.0, description="theta of the theta scheme (0.5 = Crank-Nicolson).")
    porosity_source: bool = Field(True, description="Two phases, SPH-FD: keep the third term of eq. 4.53, -E_m/(1-n) dn/dt, with the skeleton's porosity rate from the fluid's flux through it over the step under the drag's exact decay (the step mean (1 - exp(-dt/tau)) tau/dt of the relative velocity: all of it for a loose drag, tau/dt where the drag locks the phases). false drops the term.")
    unloading: Literal["to_zero", "terzaghi"] = Field("to_zero", description="What an undrained decrease of the load (a column that thins, or runs onto a steeper face) does to the excess pore pressure (the height term of eq. 4.53 / 4.63; docs/pore-pressure-bounds.md). to_zero (the default): the excess falls by rho' |dL| while the fluid carries one, but not below zero, the rest comes off the grain contacts, so 0 <= p_rel <= 1 without a permeable zone, entrainment or the porosity term. terzaghi: eq. 4.63 taken literally both ways (elastic unloading): the fluid sheds the whole decrease and a drained column that thins goes into suction, p_rel = 1 - (1 - p_rel0) L0 / L.")
    initial_profile: Literal["linear", "cosine", "uniform"] = Field("linear", description="Initial excess pore pressure through the depth of the FD columns: linear p_rel rho' g (h - z) (the default: the same p_rel at every depth, a liquefied start is p_rel = 1 through the depth, thesis Figure 5-12a), cosine (the quarter-cosine model's own shape, eq. 4.56; its excess exceeds the overburden above the base for p_rel = 1) or uniform (the basal value below a drained surface). The cosine model always uses its cosine.")


def _law_table(table, v, field: str):
    """Before the union validates ``v``: a clear error naming ``field`` for a missing or
    unknown ``law`` (the union's own message would list tags without saying which key)."""
    if v is not None:
        table.check_name(v, field)
    return v


class ModelSection(_Strict):
    phases: Literal[1, 2, "auto"] = Field("auto", description="1 (mixture), 2 (solid + fluid node sets) or auto.")
    rheology: RheologyLaw = Field(default_factory=lambda: VoellmyParams(phi_deg=30.0, xi=1000.0),
                                  description="Basal law of the mixture / solid: {law = ..., params}.")
    fluid_rheology: RheologyLaw | None = Field(None, description="Basal law of the fluid phase (two-phase).")
    interaction: DragLaw | None = Field(None, description="Drag law between phases (two-phase).")
    pore_pressure: PorePressureSection = Field(default_factory=PorePressureSection)
    erosion: ErosionLaw = Field(default_factory=NoErosionParams, description="Entrainment law.")
    curvature: bool = Field(True, description="Add the centripetal acceleration v^2/r_c to g in the basal normal stress.")

    @field_validator("rheology", "fluid_rheology", mode="before")
    @classmethod
    def _law_name(cls, v, info):
        return _law_table(RHEOLOGY, v, f"model.{info.field_name}")

    @field_validator("interaction", mode="before")
    @classmethod
    def _drag_name(cls, v):
        return _law_table(DRAG, v, "model.interaction")

    @field_validator("erosion", mode="before")
    @classmethod
    def _erosion_name(cls, v):
        return _law_table(EROSION, v, "model.erosion")

    @field_validator("fluid_rheology")
    @classmethod
    def _fluid_law(cls, v):
        if v is not None and not {"fluid", "mixture"} & set(RHEOLOGY[v.law].phases):
            raise ValueError(f"law '{v.law}' is not valid for the fluid phase")
        return v

    @model_validator(mode="after")
    def _phases(self):
        if self.phases == 1 and self.fluid_rheology is not None:
            raise ValueError("model.fluid_rheology: a fluid law was given for a one-phase run (phases = 1)")
        if self.phases == 1 and self.interaction is not None:
            raise ValueError("model.interaction: a drag law was given for a one-phase run (phases = 1)")
        if self.phases == 2 and self.interaction is None:
            raise ValueError("model.interaction: a two-phase run needs a drag law")
        return self


# --------------------------------------------------------------------------- [numerics]
FIDELITY = {
    # Particle spacing as a resolution of the scene: ``spacing_cells`` x the DTM cell, but
    # never coarser than the release's smallest extent over ``across_1d`` / ``across_2d``
    # nodes; in 1D, the release's thickness over ``depth_1d`` nodes (a dam break's wave scales
    # with its depth, not with its reservoir's length: a 50 m reservoir 1 m deep is resolved
    # like a 10 m one), never coarser than the release length over ``across_1d`` nodes and
    # never finer than ``max_1d`` nodes over it; integrator and CFL number. Measured in benchmarks/bench_fidelity.py and
    # docs/accuracy-vs-cost.md: the spatial error dominates and RK4 costs twice Heun's
    # evaluations for the same error, so every preset uses Heun; RK4 (the thesis's) stays
    # available as numerics.integrator = "rk4". ``standard`` keeps the thesis rule at CFL 0.25:
    # the convergence study (benchmarks/bench_convergence.py) found the Lagrangian rule at 0.125
    # within 1 % runout / 2 % footprint of the finest run on the incline and avaAlr where the
    # thesis rule at 0.25 missed the footprint by 0.5 points, but the study's footprints move
    # +-2.5 % between runs (its tracer grids the peaks every half cell), the Lagrangian rule
    # took 6-40 % more steps on the real paths, and it let a 2 mm layer's front overshoot its
    # Voellmy steady speed by 13 % (test_extremes.py bounds it at 5 %; the thesis rule 4 %). In
    # 1D the thesis rule at 0.25 has the lower Ritter errors (L1 1.12 % against 1.29 %).
    # The 2D spacings against the finest run (issue 18 item 3; bench_convergence.py resolution,
    # convergence_resolution_fine.json): on avaAlr every spacing from 0.5x to 3x keeps the
    # runout within 1 % of 0.37x (12,313 nodes), so the runout does not choose; with the
    # footprint too, 0.5x (-0.07 % runout, -0.75 % footprint) is the coarsest spacing that and
    # every finer one keep within 1 % (0.75x: -0.99 %, -1.18 %), so ``high`` stays 0.5x.
    "screening": {"time_step": "thesis", "depth_1d": 6, "max_1d": 600, "spacing_cells": 2.0, "across_1d": 60, "across_2d": 6, "integrator": "heun", "cfl": 0.3},
    "standard": {"time_step": "thesis", "time_step_1d": "thesis", "cfl_1d": 0.25, "depth_1d": 20, "max_1d": 2000, "spacing_cells": 1.0, "across_1d": 200, "across_2d": 12, "integrator": "heun", "cfl": 0.25},
    "high": {"time_step": "thesis", "depth_1d": 60, "max_1d": 6000, "spacing_cells": 0.5, "across_1d": 600, "across_2d": 24, "integrator": "heun", "cfl": 0.25},
}


class NumericsSection(_Strict):
    fidelity: Literal["screening", "standard", "high"] = Field("standard", description="Preset for spacing, integrator, time-step rule and CFL (screening: thesis rule, 0.3; standard: thesis, 0.25; high: thesis, 0.25): the spacing is 2x (screening), 1x (standard) or 0.5x (high) the DTM cell, no coarser than the release's smallest extent over 6 / 12 / 24 nodes (2D); in 1D the release's largest thickness over 6 / 20 / 60 nodes, no coarser than the release length over 60 / 200 / 600 nodes and no finer than over 600 / 2000 / 6000.")
    spacing: float | None = Field(None, gt=0.0, description="Initial particle spacing (m); default from fidelity.")
    max_particles: int = Field(2_000_000, gt=0, description="Particle budget: a preset spacing that would exceed it is coarsened to it (with a warning); a given spacing or count that exceeds it is refused.")
    particles: int | None = Field(None, gt=0, description="Target particle count of the release (instead of spacing).")
    kernel: Literal["cubic", "quartic", "gaussian"] = Field("cubic", description="SPH kernel.")
    integrator: Literal["euler", "heun", "rk4"] | None = Field(None, description="Time integrator; default from fidelity.")
    cfl: float | None = Field(None, gt=0.0, le=1.0, description="CFL number of eq. 4.76; default from fidelity.")
    smoothing: Literal["constant", "monaghan", "benz"] = Field("monaghan", description="Smoothing length: constant, or variable with the depth (Monaghan eq. 4.77, default; Benz eq. 4.78-4.79).")
    smoothing_factor: float = Field(1.3, ge=0.8, le=3.0, description="h_sm / spacing (constant) or k of eq. 4.77.")
    smoothing_max_factor: float | None = Field(None, ge=1.0, le=100.0, description="Cap of a variable h_sm over its initial value (default 50 in 1D, 2 in 2D: the cell list grows with the largest h_sm).")
    stop_ke_fraction: float = Field(0.01, ge=0.0, lt=1.0, description="Stop once the kinetic energy falls below this fraction of its peak (see stop_rule); 0 runs to end_time.")
    stop_rule: Literal["energy", "energy_and_moving", "energy_and_reach", "energy_and_front"] = Field("energy_and_front", description="energy: stop on the kinetic energy alone (as AvaFrame's stopCrit); energy_and_moving: also wait until less than 1 % of the volume moves faster than 0.1 m/s; energy_and_front: also wait until what the time left to end_time can still change at the current rates is within half the tolerances: the front's reach (the farthest node deeper than report.front_threshold from the runout origin) by 0.5 % and the footprint (cells whose peak depth exceeded report.front_threshold) by 1 %, the rates taken over the trailing eighth of the simulated time from 10 times the energy threshold on; or until neither the fastest 1 % of the volume nor the front can move a DTM cell before end_time (simulated time set by the flow, not by output_interval; a trickle of cells or a tail moving inside the footprint does not hold the run open, a front still advancing does; the default, docs/accuracy-vs-cost.md); energy_and_reach: as energy_and_moving, or stop once the fastest 1 % of the volume, its speed decaying with the kinetic energy's current rate, cannot move one DTM cell before end_time (a creeping tail does not hold the run open).")
    time_step: Literal["lagrangian", "thesis"] | None = Field(None, description="Time-step rule: lagrangian, h / (wave speed + largest relative speed to a neighbour) and the force condition; thesis, eq. 4.76 (with the advective speed). Both times the CFL number. Default from fidelity (docs/accuracy-vs-cost.md).")
    neighbour_skin: float = Field(0.2, ge=0.0, le=2.0, description="Verlet skin of the neighbour lists as a fraction of the kernel support of the mean smoothing length (-); the lists are rebuilt before any pair could be missed.")
    artificial_viscosity: float = Field(0.3, ge=0.0, le=5.0, description="Monaghan artificial viscosity alpha (-).")
    velocity_mixing: float = Field(0.0, ge=0.0, le=1000.0, description="c_lat: lateral momentum exchange (-); each step relaxes a node's velocity toward the kernel-weighted mean of its neighbours' at the rate c_lat |v_mean - v| / sqrt(A) (A = vol/H, the node's plan area), implicitly; AvaFrame com1DFA's artificial viscosity (viscOption = 1) with its subgridMixingFactor = c_lat (100 there). 0 (default): off. See docs/lateral-spreading.md.")
    height: Literal["shepard", "summation"] = Field("shepard", description="Depth by normalized (eq. 4.80) or plain summation (eq. 4.65).")
    max_steps: int = Field(2_000_000, gt=0, description="Hard cap on time steps.")
    threads: int | None = Field(None, gt=0, description="Numba threads of the run (default: 1 below 20,000 nodes, where a parallel region costs more than it saves and a worker shares the cores with others; all cores above).")

    def resolved(self, dim: int) -> dict:
        p = FIDELITY[self.fidelity]
        return {
            "integrator": self.integrator or p["integrator"],
            "time_step": self.time_step or p.get(f"time_step_{dim}d", p["time_step"]),
            "cfl": self.cfl or p.get(f"cfl_{dim}d", p["cfl"]),
            "particles": self.particles,
            "spacing_cells": p["spacing_cells"],
            "across": p[f"across_{dim}d"],
            "depth_1d": p["depth_1d"],
            "max_1d": p["max_1d"],
        }


class IntensitySection(_Strict):
    """``intensity.tif``: the intensity class of every cell the flow reached (engine/products.py
    intensity_classes): 0 not reached (max_depth <= report.front_threshold), 1 low, 2 medium,
    3 high; nodata outside the DTM's valid cells."""

    by: Literal["pressure", "depth_speed"] = Field("pressure", description="What the classes are drawn by: 'pressure' (peak pressure rho v^2 of max_pressure.tif, kPa; the avalanche zoning habit) or 'depth_speed' (the higher of the class by peak depth and the class by peak depth x peak speed; the flood and debris-flow habit).")
    pressure: tuple[float, float] = Field((3.0, 30.0), description="Peak pressure thresholds (kPa) [low/medium, medium/high]: low < 3 <= medium < 30 <= high. Default from the Swiss avalanche zoning guideline (BFF/SLF 1984, Richtlinien zur Beruecksichtigung der Lawinengefahr bei raumwirksamen Taetigkeiten): red zone p >= 30 kPa, blue zone 3-30 kPa, yellow < 3 kPa (the zones also carry a return period, which one run does not; this is the intensity only).")
    depth: tuple[float, float] = Field((0.5, 2.0), description="Peak depth thresholds (m) [low/medium, medium/high] of by = 'depth_speed'. Default from the Swiss flood hazard recommendations (BWW/BRP/BUWAL 1997, Beruecksichtigung der Hochwassergefahren bei raumwirksamen Taetigkeiten): strong h > 2 m, medium 0.5-2 m, weak h < 0.5 m.")
    depth_speed: tuple[float, float] = Field((0.5, 2.0), description="Peak depth x peak speed thresholds (m2/s) [low/medium, medium/high] of by = 'depth_speed' (each cell's max_depth times its max_speed, both maxima over time: a bound on the peak of h v). Default from the same Swiss 1997 recommendations: strong v h > 2 m2/s, medium 0.5-2 m2/s, weak < 0.5 m2/s.")

    @model_validator(mode="after")
    def _ordered(self):
        for name in ("pressure", "depth", "depth_speed"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo < hi:
                raise ValueError(f"report.intensity.{name}: thresholds must be 0 < low/medium < medium/high, "
                                 f"got [{lo:g}, {hi:g}]")
        return self


class ReportSection(_Strict):
    runout_origin: tuple[float, float] | None = Field(None, description="Origin of summary.json's runout_m, the straight-line distance (m) from this point to the farthest deposited cell (deposit depth >= front_threshold); default: the downslope edge of the release (a generated terrain) or the release's lowest node (a DTM). For the runout along a path give report.path.")
    front_threshold: float = Field(0.01, gt=0.0, description="Depth above which a point counts as reached / deposited (m).")
    quicklook: bool = Field(True, description="Write quicklook.png (maps of peak depth, peak speed and peak pressure or the intensity classes over hillshade, with the release outline, scale bar and north arrow; front against time). false saves the plotting library's start (~0.6 s a run), e.g. for ensemble members.")
    path: str | VectorSource | None = Field(None, description="A line down the path, from its top (a vector file holding one line, in any accepted vector format: Shapefile, GeoPackage, GeoJSON, FlatGeobuf, or one of them zipped; or {file, layer, crs}): summary.json's path gives the runout along it as AIMEC measures it (the peak-depth footprint cells, max_depth > front_threshold, within report.path_buffer of the line projected on it): the runout point's distance along the line from its first vertex, the start (the release's highest cell projected on the line) and end coordinates, the travel length between them and the travel angle from the release's top to the runout point; and profile.csv and profile.png (with report.quicklook) give the peak depth, speed and pressure along it, max and mean across the corridor, over the terrain profile. It is also [observed]'s thalweg where observed.thalweg is not given (corridor 2 x path_buffer). 2D only.")
    path_buffer: float = Field(50.0, gt=0.0, description="Half-width (m) of the corridor about report.path: the cells within this distance of the line (perpendicular to it, or from its ends) are projected on it. 50 m is half AIMEC's usual 100 m domain width.")
    intensity: IntensitySection | None = Field(None, description="Write intensity.tif, the intensity class of every reached cell (0 not reached, 1 low, 2 medium, 3 high) by peak pressure (default, the Swiss avalanche zoning's 3 and 30 kPa) or by peak depth and depth x speed (the Swiss flood recommendations' 0.5 and 2 m, 0.5 and 2 m2/s); the quicklook then maps the classes in place of the pressure. Give {} for the defaults. 2D only.")
    zones: str | None = Field(None, description="A raster of zone ids (whole numbers, any format GDAL reads, any grid and CRS: resampled to the DTM, nearest; 0 or nodata = outside every zone): summary.json's zones gives, for each zone id (and 'outside' for zone 0), the volume deposited there (the final deposit of deposit_depth.tif as vertical depth h / cos(theta) times the cell's plan area, m3), the release volume there (the released nodes' volume), the peak speed there (max_speed.tif's largest value) and the area reached (cells with max_depth > front_threshold, m2). 2D only.")
    snapshots: bool = Field(True, description="Write snapshots.nc (the gridded depth, speed and pore pressure of every output time, streamed to disk during the run; 1D runs add the node profiles). false: no snapshots.nc, every other product is written; the output cost then does not grow with the number of output times.")


class ObservedSection(_Strict):
    """An observed event to score every run against (engine/scores.py)."""

    polygon: str | None = Field(None, description="Observed deposit or affected area: polygons of a vector file (Shapefile, GeoPackage, GeoJSON, FlatGeobuf, zipped).")
    depth: str | None = Field(None, description="Observed depth raster (m), any format GDAL reads (a peak flow depth or a deposit depth); its footprint is depth > observed.threshold.")
    threshold: float | None = Field(None, ge=0.0, description="Observed depth (m) above which a cell is in the observed footprint (observed.depth); default: the simulated footprint's threshold (observed.simulated_threshold, else report.front_threshold), so that a run scored against its own depth raster scores perfectly.")
    layer: str | None = Field(None, description="Layer of observed.polygon (a GeoPackage may hold several).")
    crs: str | None = Field(None, description="CRS of an observed file that has none: 'EPSG:<code>', WKT or PROJJSON.")
    thalweg: str | VectorSource | None = Field(None, description="A line down the path (vector file): runout measured along it (AIMEC-like).")
    corridor_width: float = Field(100.0, gt=0.0, description="Full width (m) of the corridor about the thalweg whose footprint cells are projected on it.")
    footprint: Literal["max_depth", "deposit_depth"] | None = Field(None, description="Which simulated raster makes the simulated footprint: the peak flow depth (affected area) or the final deposit. Default: deposit_depth against observed.polygon (a mapped deposit), max_depth against observed.depth; give max_depth for a polygon of the affected area.")
    simulated_threshold: float | None = Field(None, gt=0.0, description="Simulated depth (m) above which a cell is in the simulated footprint; default report.front_threshold.")

    @model_validator(mode="after")
    def _one(self):
        if (self.polygon is None) == (self.depth is None):
            raise ValueError("observed.polygon: give exactly one of observed.polygon or observed.depth")
        return self


class Scenario(_Strict):
    scenario: ScenarioSection
    terrain: TerrainSection
    release: ReleaseSection
    zones: ZonesSection = Field(default_factory=ZonesSection)
    material: MaterialSection = Field(default_factory=MaterialSection)
    model: ModelSection = Field(default_factory=ModelSection)
    numerics: NumericsSection = Field(default_factory=NumericsSection)
    report: ReportSection = Field(default_factory=ReportSection)
    observed: ObservedSection | None = Field(None, description="An observed event: every run writes scores.json against it.")

    @model_validator(mode="after")
    def _cross(self):
        if self.observed is not None and self.scenario.dimension != 2:
            raise ValueError("observed.polygon: scores against an observed event need scenario.dimension = 2")
        two = self.model.phases == 2 or (self.model.phases == "auto" and self.model.interaction is not None)
        if two and not (0.0 < 1.0 - self.release.solid_fraction < 1.0):
            raise ValueError("release.solid_fraction: a two-phase run needs a porosity 1 - solid_fraction in (0, 1)")
        if two and not self.material.rho_s > self.material.rho_w > 0:
            raise ValueError("material.rho_s: a two-phase run needs rho_s > rho_w > 0")
        water = water_modelled(self)
        if water is not None and not self.material.rho_s > self.material.rho_w:
            raise ValueError(f"material.rho_s: must be greater than material.rho_w = {self.material.rho_w:g} where "
                             f"water is modelled ({water}); a dry flow of any density (snow, rock) takes "
                             "material.saturated = false or release.solid_fraction = 1, and pore_pressure.model "
                             "= \"none\"")
        if self.report.path is not None and self.scenario.dimension != 2:
            raise ValueError("report.path: a runout along a path needs scenario.dimension = 2")
        if self.report.zones is not None and self.scenario.dimension != 2:
            raise ValueError("report.zones: a zones report needs scenario.dimension = 2")
        if self.report.intensity is not None and self.scenario.dimension != 2:
            raise ValueError("report.intensity: an intensity map needs scenario.dimension = 2")
        if self.scenario.output_interval > self.scenario.end_time:
            self.scenario.output_interval = self.scenario.end_time
        return self


def is_saturated(scn: Scenario) -> bool:
    """Pores filled with fluid: ``material.saturated``, by default where the release has pores
    (solid_fraction < 1) and the pore fluid a density."""
    mat = scn.material
    if mat.saturated is not None:
        return mat.saturated
    return (1.0 - scn.release.solid_fraction) > 0 and mat.rho_w > 0


def water_modelled(scn: Scenario) -> str | None:
    """Where the run models pore water, the reason (two phases, a pore-pressure model, a
    saturated mixture); None for a dry run, whose densities need no order."""
    m = scn.model
    if m.phases == 2 or (m.phases == "auto" and m.interaction is not None):
        return "two phases"
    pp = m.pore_pressure.model
    if pp == "auto":
        from engine.select import choose_pore_pressure

        perm = scn.zones.permeable
        pp = choose_pore_pressure(scn, perm is not None and not (isinstance(perm, (int, float)) and perm == 0))[0]
    if pp != "none":
        return f"pore_pressure.model = {pp!r}"
    if is_saturated(scn):
        why = "material.saturated = true" if scn.material.saturated else \
            f"a saturated mixture: release.solid_fraction = {scn.release.solid_fraction:g} < 1"
        return why
    return None


def material_warnings(scn: Scenario) -> list[str]:
    """A saturated mixture the user did not ask for: ``release.solid_fraction`` left out takes its
    default 0.6 and so pores full of water, whose friction acts on the buoyant weight."""
    if "solid_fraction" in scn.release.model_fields_set or scn.material.saturated is not None:
        return []
    if not is_saturated(scn) or water_modelled(scn) in ("two phases",):
        return []
    r, mat = scn.release, scn.material
    rho = r.solid_fraction * mat.rho_s + (1 - r.solid_fraction) * mat.rho_w
    return [f"release.solid_fraction is not given: the default {r.solid_fraction:g} makes a saturated mixture "
            f"(rho = {rho:.0f} kg/m3), whose basal friction acts on the buoyant weight rho' = rho - rho_w = "
            f"{rho - mat.rho_w:.0f} kg/m3 ({100 * (rho - mat.rho_w) / rho:.0f} % of the total): give "
            "release.solid_fraction (1 for a dry flow) or material.saturated to say which is meant"]


def pore_start_warnings(scn: Scenario) -> list[str]:
    """An FD start that holds more excess above the base than the overburden there (the grains
    in tension): ``initial_profile = "cosine"`` with ``release.p_rel > 2/pi`` (``p_rel cos(pi
    zeta / 2) <= 1 - zeta`` at every depth only up to 2/pi, the ratio being pi/2 at the surface),
    or ``"uniform"`` with ``p_rel > 0``. Such a column's basal p_rel rises above 1 once it thins
    (docs/pore-pressure-bounds.md)."""
    pp, r = scn.model.pore_pressure, scn.release
    fd = pp.model == "fd" or (pp.model == "auto" and scn.zones.permeable is not None)
    prof = pp.initial_profile
    limit = {"cosine": 2.0 / math.pi, "uniform": 0.0}.get(prof)
    if not fd or limit is None or r.p_rel <= limit:
        return []
    return [f"model.pore_pressure.initial_profile = {prof!r} with release.p_rel = {r.p_rel:g}: the FD columns "
            f"start with more excess above the base than the overburden there (the {prof} profile fits under it "
            f"only for p_rel <= {limit:.3g}), so the basal p_rel rises above 1 once a column thins; "
            "initial_profile = 'linear' is the same p_rel at every depth"]


# every scenario key that names an input file (a path, or a {file = ...} table): the one list
INPUT_PATH_KEYS = [("terrain", "dtm"), ("release", "raster"), ("release", "polygon"), ("zones", "permeable"),
                   ("zones", "erodible_depth"), ("zones", "walls"), ("zones", "obstacles"), ("observed", "polygon"),
                   ("observed", "depth"), ("observed", "thalweg"), ("report", "path"),
                   ("report", "zones")]


def input_paths(scn: Scenario) -> list[tuple[str, str]]:
    """(scenario key, path as written) of every input file a validated scenario names."""
    out = []
    for sec, key in INPUT_PATH_KEYS:
        part = getattr(scn, sec)
        v = getattr(part, key, None) if part is not None else None
        if isinstance(v, str):
            out.append((f"{sec}.{key}", v))
        elif isinstance(getattr(v, "file", None), str):
            out.append((f"{sec}.{key}.file", v.file))
    return out


_LAW_FIELDS = {"rheology": RHEOLOGY, "fluid_rheology": RHEOLOGY, "interaction": DRAG, "erosion": EROSION}


def _loc(err: dict) -> str:
    """The dotted key of a pydantic error, without the union's tag after a law field
    (``model.rheology.voellmy.mu`` -> ``model.rheology.mu``)."""
    out: list[str] = []
    for p in err.get("loc", ()):
        p = str(p)
        if p.startswith("function-"):
            continue
        if out and out[-1] in _LAW_FIELDS and p in _LAW_FIELDS[out[-1]]:
            continue
        out.append(p)
    return ".".join(out)


def scenario_schema() -> dict:
    """The JSON Schema (draft 2020-12) of a scenario: every section and key with its range and
    units, and each law field as a union on ``law`` listing every law with its own parameters."""
    schema = Scenario.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema.setdefault("description", "A runout scenario (TOML or JSON); keys may be added, never renamed.")
    return schema


def read_toml(path: Path | str) -> dict:
    """A scenario file's raw table; a missing file or bad TOML is a ScenarioError on ``scenario_file``."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"file not found or unreadable: {path}", field="scenario_file")
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ScenarioError(f"not valid TOML: {e}", field="scenario_file") from None


def set_dotted(data: dict, dotted: str, value: Any, field: str | None = None) -> None:
    """Set ``a.b.c = value`` in a raw scenario table, making the sections that are missing; a
    key on the way that is not a section is a ScenarioError on ``field`` (default ``dotted``)."""
    keys = dotted.split(".")
    d = data
    for k in keys[:-1]:
        nxt = d.get(k)
        if nxt is None:
            nxt = d[k] = {}
        if not isinstance(nxt, dict):
            raise ScenarioError(f"'{k}' is not a section", field=field or dotted)
        d = nxt
    d[keys[-1]] = value


def load_scenario(source: dict | str | Path, base_dir: Path | str | None = None) -> Scenario:
    """Validate a scenario from a TOML path or a dict; errors name the dotted key."""
    data = read_toml(source) if isinstance(source, (str, Path)) else source
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        loc = _loc(err)
        msg = err.get("msg", "invalid").removeprefix("Value error, ")
        m = re.match(r"([a-z_]+(?:\.[A-Za-z_0-9]+)+): (.*)$", msg, re.S)
        if m:  # a cross-field validator names its key in the message
            loc, msg = m.group(1), m.group(2)
        if err.get("type") == "extra_forbidden":
            msg = unknown_key_message(Scenario, err.get("loc", ()))
        raise ScenarioError(msg, field=loc or "scenario") from None


def _models_in(ann) -> list[type[BaseModel]]:
    """The pydantic models an annotation holds (through unions, lists, Annotated)."""
    import typing

    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return [ann]
    out: list[type[BaseModel]] = []
    for a in typing.get_args(ann):
        out += _models_in(a)
    return out


def known_keys(root: type[BaseModel], loc) -> list[str]:
    """The keys the schema allows beside the last part of a pydantic error's ``loc`` (a law's
    union is walked through its tag, a list through its index)."""
    cands: list[type[BaseModel]] = [root]
    for part in [str(p) for p in loc[:-1]]:
        tagged = [c for c in cands if c.__name__ == part or
                  getattr(c.model_fields.get("law"), "default", None) == part]
        if tagged:
            cands = tagged
            continue
        nxt: list[type[BaseModel]] = []
        for c in cands:
            for name, f in c.model_fields.items():
                if part in (name, f.alias):
                    nxt += _models_in(f.annotation)
        if nxt:
            cands = nxt
        # else: a list index or a union's tag that names no model: stay
    keys: set[str] = set()
    for c in cands:
        for name, f in c.model_fields.items():
            keys.add(f.alias or name)
    return sorted(keys)


def unknown_key_message(root: type[BaseModel], loc) -> str:
    """'unknown key', with the nearest key the schema knows there (difflib) and the known keys."""
    import difflib

    if not loc:
        return "unknown key"
    keys = known_keys(root, loc)
    near = difflib.get_close_matches(str(loc[-1]), keys, n=1, cutoff=0.5)
    msg = "unknown key"
    if near:
        msg += f"; did you mean {near[0]!r}?"
    if keys:
        msg += f" (keys here: {', '.join(keys)})"
    return msg


def load_observed(data: dict) -> ObservedSection:
    """An ``[observed]`` table on its own (``runout score``); errors name ``observed.<key>``."""
    try:
        return ObservedSection.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        msg = err.get("msg", "invalid").removeprefix("Value error, ")
        m = re.match(r"([a-z_]+(?:\.[A-Za-z_0-9]+)+): (.*)$", msg, re.S)
        loc = "observed." + _loc(err) if _loc(err) else "observed"
        if m:
            loc, msg = m.group(1), m.group(2)
        if err.get("type") == "extra_forbidden":
            msg = unknown_key_message(ObservedSection, err.get("loc", ()))
        raise ScenarioError(msg, field=loc) from None


def canonical_json(scn: Scenario) -> str:
    """Canonical JSON (sorted keys, defaults filled) used for run ids."""
    return json.dumps(scn.model_dump(mode="json", by_alias=True), sort_keys=True, separators=(",", ":"))


def oedometric_modulus(pp: PorePressureSection) -> float:
    """E_m = k_v / alpha_oed with alpha_oed = (1 + nu) / (3 (1 - nu)) (eq. 2.9-2.10); 0 without k_v."""
    if pp.k_v is None:
        return 0.0
    alpha_oed = (1 + pp.nu) / (3 * (1 - pp.nu))
    return pp.k_v / alpha_oed


def c_v_of(scn: Scenario, K_default: float | None) -> float:
    """Consolidation coefficient c_v = K E_m / (rho_w g), E_m = k_v / alpha (docs/model.md section 6)."""
    pp = scn.model.pore_pressure
    if pp.c_v is not None:
        return pp.c_v
    K = pp.K if pp.K is not None else K_default
    if pp.k_v is None or K is None:
        return 0.0
    E_m = oedometric_modulus(pp)
    rho_w = scn.material.rho_w if scn.material.rho_w > 0 else 1000.0
    return K * E_m / (rho_w * scn.material.g)

