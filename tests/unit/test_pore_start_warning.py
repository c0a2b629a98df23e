"""An FD start above the overburden is warned (docs/pore-pressure-bounds.md): the quarter-cosine
profile ``p_rel cos(pi zeta / 2)`` stays under the overburden ``1 - zeta`` at every depth only for
``p_rel <= 2/pi`` (the ratio reaches pi/2 at the surface), the uniform one only for p_rel = 0."""

import math

import pytest

from engine.config import load_scenario, pore_start_warnings


def _scn(profile, p_rel, model="fd"):
    return load_scenario({
        "scenario": {"end_time": 1.0, "dimension": 1},
        "terrain": {"kind": "plane", "cell": 0.5},
        "release": {"box": {"x": [1.0, 3.0]}, "solid_fraction": 0.6, "p_rel": p_rel},
        "model": {"pore_pressure": {"model": model, "c_v": 0.01, "initial_profile": profile}},
    })


@pytest.mark.parametrize("profile,p_rel,warned", [
    ("cosine", 1.0, True), ("cosine", 2.0 / math.pi + 1e-6, True), ("cosine", 2.0 / math.pi, False),
    ("uniform", 0.1, True), ("uniform", 0.0, False), ("linear", 1.0, False),
])
def test_fd_start_above_the_overburden_is_warned(profile, p_rel, warned):
    w = pore_start_warnings(_scn(profile, p_rel))
    assert bool(w) == warned, w
    if warned:
        assert "model.pore_pressure.initial_profile" in w[0] and "release.p_rel" in w[0]


def test_the_cosine_model_is_not_warned():
    """The quarter-cosine model tracks the base alone; its profile has no body to exceed."""
    assert pore_start_warnings(_scn("cosine", 1.0, model="cosine")) == []


def test_the_bound_of_the_cosine_start():
    """2/pi is where p_rel cos(pi zeta / 2) first touches 1 - zeta: below it the start is under the
    overburden at every depth, just above it not near the surface."""
    z = [k / 1000 for k in range(1000)]
    assert all(2 / math.pi * math.cos(math.pi * x / 2) <= 1 - x + 1e-12 for x in z)
    assert any(0.65 * math.cos(math.pi * x / 2) > 1 - x for x in z)
