"""Every scenario in scenarios/ validates and smoke-runs a few steps (HOUSE_STYLE 9)."""

from pathlib import Path

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario
from engine.scene import build_scene
from engine.solver import simulate

SCEN = sorted((Path(__file__).parent.parent / "scenarios").glob("*.toml"))


@pytest.mark.parametrize("path", SCEN, ids=[p.stem for p in SCEN])
def test_scenario_smoke(path):
    scn = load_scenario(path)
    info = api.inspect(scn, path.parent)
    assert info["n_particles"] > 0
    scene = build_scene(scn, path.parent)
    phys, num, P, _ = api.prepare(scn, scene)
    num.max_steps = 5
    v0 = P.M.sum()
    res = simulate(P, scene.terrain, scene.walls, phys, num, scn.scenario.end_time, scn.scenario.output_interval)
    assert res.n_steps == 5
    assert np.all(np.isfinite(res.particles.x)) and np.all(np.isfinite(res.particles.v))
    assert np.all(res.particles.H[res.particles.active] >= 0)
    assert abs(res.particles.M.sum() - v0) <= 1e-12 * v0
