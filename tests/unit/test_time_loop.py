"""The time loop as a pipeline (engine/solver.py, engine/rhs.py, engine/integrators.py):

* ``numerics.time_step`` takes ``lagrangian`` or ``thesis`` and nothing else (the error names
  the key); the Lagrangian step leaves out the advective speed (a uniformly moving layer gets
  a larger step than under eq. 4.76) and both obey the force condition;
* the Verlet lists are kept between the stages of a step (fewer builds than evaluations), and
  a run with lists kept equals a run rebuilt at every evaluation (skin 0) to round-off;
* an evaluation allocates no array once prepared (numpy's allocations traced);
* every run says why it ended: ``end_time``, ``stopped`` (criterion met), ``at_rest``.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario
from engine.errors import ScenarioError
from engine.integrators import TIME_STEP_RULES, time_step
from engine.rhs import model_for
from engine.scene import build_scene


def _slope(end=3.0, **num):
    return {
        "scenario": {"name": "slope", "end_time": end, "output_interval": 0.5, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 30.0, "length": 200.0, "cell": 0.5},
        "release": {"box": {"x": [10.0, 30.0], "thickness": 1.0}, "solid_fraction": 1.0},
        "model": {"rheology": {"law": "voellmy", "mu": 0.2, "xi": 500.0}, "pore_pressure": {"model": "none"}},
        "numerics": {"spacing": 0.25, **num},
    }


def test_time_step_names_are_checked():
    with pytest.raises(ScenarioError) as ei:
        load_scenario({**_slope(), "numerics": {"time_step": "adaptive"}})
    assert ei.value.field == "numerics.time_step"
    for name in TIME_STEP_RULES:
        assert load_scenario({**_slope(), "numerics": {"time_step": name}}).numerics.time_step == name


def test_lagrangian_step_leaves_out_the_advective_speed():
    """Nodes moving together at 20 m/s over a wave speed of 3 m/s: eq. 4.76 gives
    h / (20 + 3), the Lagrangian rule h / (3 + 0) (no relative speed); the force condition
    sqrt(h / |a|) bounds both."""
    n = 50
    h = np.full(n, 0.5)
    gp = np.full(n, 9.0)
    Hw = np.full(n, 1.0)  # c = sqrt(9 * 1) = 3
    speed = np.full(n, 20.0)
    vrel = np.zeros(n)
    a = np.zeros((n, 2))
    act = np.ones(n, np.bool_)
    lag = time_step(h, gp, Hw, speed, vrel, a, act, TIME_STEP_RULES["lagrangian"])
    th = time_step(h, gp, Hw, speed, vrel, a, act, TIME_STEP_RULES["thesis"])
    assert lag == pytest.approx(0.5 / 3.0, rel=1e-9)
    assert th == pytest.approx(0.5 / 23.0, rel=1e-9)
    a[:, 0] = 100.0  # force condition sqrt(0.5 / 100) = 0.0707
    assert time_step(h, gp, Hw, speed, vrel, a, act, 0) == pytest.approx(np.sqrt(0.005), rel=1e-6)


def _run(d):
    scn = load_scenario(d)
    scene, rec, res, choice = api.simulate_scenario(scn)
    return scn, scene, rec, res, choice


def test_lists_are_kept_and_equal_rebuilding_every_evaluation():
    """Heun (2 evaluations a step): with the default skin the list is built fewer times than
    there are evaluations; the positions equal those of a run with skin 0 (a rebuild before
    every evaluation in which anything moved) to 1e-9 m after 1 s of flow."""
    _, _, _, kept, _ = _run(_slope(end=1.0))
    _, _, _, fresh, _ = _run(_slope(end=1.0, neighbour_skin=0.0))
    assert kept.n_steps == fresh.n_steps
    assert kept.n_neighbour_builds < kept.n_rhs
    assert fresh.n_neighbour_builds >= kept.n_steps  # skin 0: rebuilt at (almost) every evaluation
    assert np.abs(kept.particles.x - fresh.particles.x).max() < 1e-9
    assert np.abs(kept.particles.v - fresh.particles.v).max() < 1e-9


@pytest.mark.parametrize("dim", [1, 2, "two-phase with walls"])
def test_an_evaluation_allocates_no_array(dim):
    """Once prepared, ``model.evaluate`` with the list kept allocates no numpy array: the
    numpy allocations traced over 20 evaluations stay below 4 KiB (the tracemalloc domain
    of numpy's data buffers). Cases: 1D and 2D one phase, 1D two phases between end walls
    (ghosts)."""
    d = _slope()
    if dim == "two-phase with walls":
        d["terrain"]["end_walls"] = True
        d["release"] = {"box": {"x": [0.0, 30.0], "thickness": 1.0}, "solid_fraction": 0.6}
        d["material"] = {"rho_s": 2500.0, "rho_w": 1000.0}
        d["model"] = {"phases": 2, "rheology": {"law": "voellmy", "phi_deg": 20.0, "xi": 500.0},
                      "fluid_rheology": {"law": "newtonian", "mu": 1e-3},
                      "interaction": {"law": "anderson_jackson", "V_T": 1e-3, "m": 1.0},
                      "pore_pressure": {"model": "none"}}
    if dim == 2:
        d["scenario"]["dimension"] = 2
        d["terrain"]["width"] = 40.0
        d["release"]["box"]["y"] = [-5.0, 5.0]
        d["numerics"]["spacing"] = 1.0
    scn = load_scenario(d)
    scene = build_scene(scn, None)
    phys, num, P, _ = api.prepare(scn, scene)
    m = model_for(P, scene.terrain, scene.walls, phys, num)
    m.prepare(P, 2)
    out = m.stages[0]
    m.evaluate(P, P.x, P.v, out)
    m.evaluate(P, P.x, P.v, out)
    tracemalloc.start()
    base = tracemalloc.take_snapshot()
    for _ in range(20):
        m.evaluate(P, P.x, P.v, out)
    snap = tracemalloc.take_snapshot()
    tracemalloc.stop()
    flt = [tracemalloc.DomainFilter(True, np.lib.tracemalloc_domain)]
    grown = sum(s.size_diff for s in snap.filter_traces(flt).compare_to(base.filter_traces(flt), "filename")
                if s.size_diff > 0)
    assert grown < 4096, f"{grown} bytes of numpy arrays allocated over 20 evaluations"
    assert np.all(np.isfinite(out.a)) and out.H.max() > 0


def test_every_run_says_why_it_ended():
    """end_time: a flow still moving at 2 s; stopped: Voellmy on a slope onto a flat that
    halts (kinetic energy below 1 % of its peak); at_rest: mu above the slope holds the mass."""
    scn, scene, rec, res, ch = _run(_slope(end=2.0))
    assert res.stop_reason == "end_time" and res.stopped_at_s is None
    s = api.summary_of(scn, scene, rec, res, ch)
    assert s["stop_reason"] == "end_time" and "end_time" in s["stop_reason_text"]
    d = _slope(end=200.0)
    d["terrain"] = {"kind": "incline_to_flat", "slope_deg": 30.0, "length": 60.0, "transition_radius": 10.0,
                    "flat_length": 300.0, "cell": 0.5}
    d["model"]["rheology"] = {"law": "frictional", "phi_deg": 25.0}
    _, _, _, res, _ = _run(d)
    assert res.stop_reason == "stopped" and res.stopped_at_s is not None and res.t < 200.0
    # a thin layer on 20 deg under phi = 30 deg: its edge pressure stays below the friction
    # margin (tests/verification/test_coulomb_stop.py), so nothing ever moves
    d = _slope(end=5.0)
    d["terrain"]["slope_deg"] = 20.0
    d["release"]["box"]["thickness"] = 0.05
    d["model"]["rheology"] = {"law": "frictional", "phi_deg": 30.0}
    _, _, _, res, _ = _run(d)
    assert res.stop_reason == "at_rest" and res.peak_ke == 0.0


def test_sorting_by_cell_changes_nothing_but_the_memory_order(monkeypatch):
    """Nodes given in a shuffled order and sorted by neighbour-list cell at every rebuild
    (forced here on a small 2D run): the result, returned in the order the nodes were given,
    equals the unsorted run's (shuffled alike) to 1e-9 m, and so do the snapshots."""
    from engine import solver

    d = _slope(end=1.0)
    d["scenario"]["dimension"] = 2
    d["terrain"]["width"] = 40.0
    d["release"]["box"]["y"] = [-5.0, 5.0]
    d["numerics"]["spacing"] = 1.0
    seen = {}

    def grab(tag):
        def f(s):
            seen.setdefault(tag, []).append(s["x"].copy())
        return f

    scn = load_scenario(d)
    plain = api.simulate(*_prepared(scn), scn.scenario.end_time, 0.5, on_output=grab("plain"))
    monkeypatch.setattr(solver, "SORT_MIN_NODES", 0)
    calls = []
    real = solver._sort_by_cell
    monkeypatch.setattr(solver, "_sort_by_cell", lambda *a: (calls.append(1), real(*a)))
    P, *rest = _prepared(scn)
    q = np.random.default_rng(7).permutation(P.n)
    for name in P.FIELDS:
        if getattr(P, name) is not None:
            setattr(P, name, np.ascontiguousarray(getattr(P, name)[q]))
    sorted_ = api.simulate(P, *rest, scn.scenario.end_time, 0.5, on_output=grab("sorted"))
    assert len(calls) >= 2  # it did sort, at more than one rebuild
    assert sorted_.particles.order is None
    assert np.abs(plain.particles.x[q] - sorted_.particles.x).max() < 1e-9
    assert len(seen["plain"]) == len(seen["sorted"]) >= 3
    for a, b in zip(seen["plain"], seen["sorted"], strict=True):
        assert np.abs(a[q] - b).max() < 1e-9


def _prepared(scn):
    scene = build_scene(scn, None)
    phys, num, P, _ = api.prepare(scn, scene)
    return P, scene.terrain, scene.walls, phys, num
