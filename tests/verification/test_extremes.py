"""Numerics at the extremes (steep slopes, millimetre layers, stiff consolidation, very low
permeability): each run stays finite, starts from the release's volume, grids its final
state to a raster holding that volume and never shows a negative depth; thin layers do not blow up under the turbulent friction of Voellmy."""

import math

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario


def _run(slope, thickness, law, pp=None, dim=1, end=3.0, solid_fraction=1.0, p_rel=0.0):
    d = {"scenario": {"end_time": end, "output_interval": 0.5, "dimension": dim},
         "terrain": {"kind": "incline_to_flat", "slope_deg": slope, "length": 30.0, "flat_length": 60.0,
                     "transition_radius": 5.0, "cell": 0.1, "width": 4.0},
         "release": {"box": {"x": [2.0, 6.0], "y": [-1.0, 1.0], "thickness": thickness},
                     "solid_fraction": solid_fraction, "p_rel": p_rel},
         "model": {"phases": 1, "rheology": law, "pore_pressure": pp or {"model": "none"}},
         "numerics": {"stop_ke_fraction": 0.0, "fidelity": "screening"}}
    scn = load_scenario(d)
    scene, rec, res, choice = api.simulate_scenario(scn)
    P = res.particles
    assert np.all(np.isfinite(P.x)) and np.all(np.isfinite(P.v)) and np.all(np.isfinite(P.pb))
    assert np.all(P.H[P.active] >= 0.0)
    # the release holds the box's volume: plan length 4 m (x 2 width 2 m in 2D) x the normal
    # thickness / cos(slope) (the box lies on the incline), to 1e-9
    exact = 4.0 * thickness / math.cos(math.radians(slope)) * (2.0 if dim == 2 else 1.0)
    assert abs(scene.vol.sum() - exact) <= 1e-9 * exact
    # the final depth raster holds the nodes' volume (vertical depth x plan cell), within 3 %
    ter = scene.terrain
    cos = 1.0 / np.sqrt(1.0 + ter.derivs[1] ** 2 + ter.derivs[2] ** 2)
    raster = float((rec.last["depth"] / cos).sum() * ter.dx * (ter.dy if dim == 2 else 1.0))
    nodes = float(P.vol[P.active].sum())
    assert abs(raster - nodes) <= 0.03 * nodes, (raster, nodes)
    assert np.all(np.isfinite(rec.max_depth)) and rec.max_depth.min() >= 0.0
    return res, rec


@pytest.mark.parametrize("slope", [60.0, 75.0])
def test_steep_slopes(slope):
    res, rec = _run(slope, 1.0, {"law": "voellmy", "mu": 0.3, "xi": 500.0})
    # the bed-parallel speed is bounded by free fall along the slope
    assert res.particles.v.max() < 9.81 * 3.0 + 1.0


@pytest.mark.parametrize("thickness", [0.002, 0.01])
def test_millimetre_layers(thickness):
    res, rec = _run(35.0, thickness, {"law": "voellmy", "mu": 0.2, "xi": 500.0})
    # a thin layer reaches (nearly) its turbulent equilibrium speed, far below free fall
    assert rec.max_speed.max() < 5.0


def test_stiff_consolidation_and_liquefied_start():
    pp = {"model": "fd", "c_v": 10.0, "k_v": 1e8, "nz": 30, "scheme": "auto"}
    _run(30.0, 0.005, {"law": "frictional", "phi_deg": 30.0}, pp=pp, solid_fraction=0.6, p_rel=1.0)
    pp = {"model": "cosine", "c_v": 1e-9, "k_v": 1e6}
    _run(30.0, 1.0, {"law": "frictional", "phi_deg": 30.0}, pp=pp, solid_fraction=0.6, p_rel=1.0)
