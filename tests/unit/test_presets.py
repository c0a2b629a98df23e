"""Presets set a resolution of the scene, not a count (engine/scene.py:_spacing):

* 2D: spacing = spacing_cells x the DTM cell (2, 1, 0.5), no coarser than the release's
  smallest extent over 6 / 12 / 24 nodes; 1D: the release's thickness over 6 / 20 / 60 nodes,
  no coarser than the release length over 60 / 200 / 600 nodes, no finer than over 600 / 2000 /
  6000 (a dam break's wave scales with its depth, not with its reservoir's length);
* the count is estimated from the release area before any node exists and held to
  ``numerics.max_particles``: a preset is coarsened to it with a warning, a given spacing or
  count over it is refused naming the key.
"""

from __future__ import annotations

import math

import pytest

from engine.config import load_scenario
from engine.errors import ScenarioError
from engine.scene import build_scene


def _scn(fidelity="standard", dim=2, cell=5.0, box_y=(-40.0, 40.0), **num):
    d = {
        "scenario": {"end_time": 1.0, "dimension": dim},
        "terrain": {"kind": "plane", "slope_deg": 30.0, "length": 400.0, "cell": cell},
        "release": {"box": {"x": [50.0, 150.0], "thickness": 2.0}, "solid_fraction": 1.0},
        "model": {"rheology": {"law": "voellmy", "mu": 0.2, "xi": 1000.0}, "pore_pressure": {"model": "none"}},
        "numerics": {"fidelity": fidelity, **num},
    }
    if dim == 2:
        d["terrain"]["width"] = 200.0
        d["release"]["box"]["y"] = list(box_y)
    return load_scenario(d)


# high stays 0.5x, measured: on avaAlr 0.5x keeps runout -0.07 % and footprint -0.75 % of the
# 0.37x run, 0.75x -0.99 % and -1.18 % (docs/accuracy-vs-cost.md "Resolution (item 3)").
@pytest.mark.parametrize("fidelity,factor", [("screening", 2.0), ("standard", 1.0), ("high", 0.5)])
def test_2d_spacing_follows_the_dtm_cell(fidelity, factor):
    """A 100 m x 80 m release on 5 m cells: 10 / 5 / 2.5 m (the extent floor, 80 m over 6 /
    12 / 24 = 13.3 / 6.7 / 3.3 m, is coarser); on 20 m cells the floor takes over."""
    sc = build_scene(_scn(fidelity), None)
    assert sc.spacing == pytest.approx(factor * 5.0)
    assert sc.n == round(100 / sc.spacing) * round(80 / sc.spacing)
    across = {"screening": 6, "standard": 12, "high": 24}[fidelity]
    coarse = build_scene(_scn(fidelity, cell=20.0), None)
    assert coarse.spacing == pytest.approx(min(factor * 20.0, 80.0 / across))


def _scn_1d(fidelity, length, thickness):
    d = {
        "scenario": {"end_time": 1.0, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 0.0, "length": length + 20.0, "cell": 0.01},
        "release": {"box": {"x": [0.0, length], "thickness": thickness}, "solid_fraction": 1.0},
        "model": {"rheology": {"law": "voellmy", "mu": 0.2, "xi": 1000.0}, "pore_pressure": {"model": "none"}},
        "numerics": {"fidelity": fidelity},
    }
    return load_scenario(d)


@pytest.mark.parametrize("fidelity,per_depth,across,most", [("screening", 6, 60, 600), ("standard", 20, 200, 2000),
                                                           ("high", 60, 600, 6000)])
def test_1d_spacing_follows_the_release_depth(fidelity, per_depth, across, most):
    """A 1 m deep dam break is resolved at 1 m / 6, 20, 60 whatever its reservoir's length
    (10 m: 60 / 200 / 600 nodes as before, 50 m: five times as many); a 15 m reservoir 10 m
    deep keeps the release over 60 / 200 / 600 nodes; a 500 m one 1 m deep is held at 600 /
    2000 / 6000 nodes."""
    for length, thick, spacing in ((10.0, 1.0, 1.0 / per_depth), (50.0, 1.0, 1.0 / per_depth),
                                   (15.0, 10.0, 15.0 / across), (500.0, 1.0, 500.0 / most)):
        sc = build_scene(_scn_1d(fidelity, length, thick), None)
        assert sc.spacing == pytest.approx(spacing)
        assert sc.n == round(length / spacing)


def test_a_preset_over_the_budget_is_coarsened_with_a_warning():
    sc = build_scene(_scn("high", max_particles=500), None)  # high wants 40 x 32 = 1280
    assert sc.n <= 500 * 1.1 and sc.spacing == pytest.approx(math.sqrt(8000.0 / 500))
    assert sc.warnings and "max_particles" in sc.warnings[0] and "coarsened" in sc.warnings[0]
    assert build_scene(_scn("high"), None).warnings == []


@pytest.mark.parametrize("key,value", [("spacing", 0.5), ("particles", 100_000)])
def test_a_given_spacing_or_count_over_the_budget_is_refused(key, value):
    with pytest.raises(ScenarioError) as ei:
        build_scene(_scn(**{key: value, "max_particles": 10_000}), None)
    assert ei.value.field == f"numerics.{key}" and "max_particles" in ei.value.message
