"""Relative pore pressure stays physical (thesis eq. 4.51-4.53, 4.63, 5.3; docs/pore-pressure-bounds.md).

``p_rel = p_b / (rho' g cos(theta) h)`` with ``h`` the node's current normal depth, the basal
excess over the buoyant weight of the column. ``0 <= p_rel <= 1`` is the fluid carrying between
none and all of that weight: above 1 the grains would be in tension, below 0 the water in
suction. The height source of eq. 4.53 / 4.63 is the rate of the effective overburden ``L = g
cos(theta) h`` (eq. 3.189, the centrifugal term neglected as the thesis does there):

* loading (``L`` grows), undrained: the fluid takes the increment, ``p_b += rho' dL``, so a
  thickening raises ``p_rel`` toward 1 and never above it (eq. 4.63 as written);
* unloading: the excess falls by ``rho' |dL|`` while there is one, but not below zero; the rest
  comes off the grain contacts (``engine.substeps.undrained_load``).

So with ``L*`` the load the grains carry (``L* = L - p_b / rho'``), undrained,

    L*(t) = min((1 - p_rel(0)) L(0), min_{s <= t} L(s)),    p_rel(t) = 1 - L*(t) / L(t)      (*)

at every node, whatever path its depth took; consolidation only drains ``p_rel`` toward 0 (the
exact decay ``exp(-beta dt)`` of eq. 4.62-4.64 never crosses it). Without a permeable zone,
entrainment or the porosity term (none here), a release at ``0 <= p_rel <= 1`` therefore keeps
``0 <= p_rel <= 1`` at every node and every output. (With eq. 4.63's unloading taken literally
below zero, Terzaghi's ``p_rel = 1 - (1 - p_rel(0)) L(0) / L(t)``, the Johnsons Landing-like run
gave p_rel down to -7.9 where a drained node crosses the steep face above the bench, its load
falling 16-fold within 1.5 s.)
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from engine.assemble import prepare
from engine.config import load_scenario, read_toml
from engine.scene import build_scene
from engine.solver import simulate

SCEN = Path(__file__).resolve().parents[2] / "scenarios"


class _Floor:
    """Every accepted state (``step``, called by the time loop): the running minimum of each
    node's load ``g cos(theta) h`` in the nodes' original order (the ``min_{s <= t} L(s)`` of
    (*)), and each output (``__call__``)."""

    def __init__(self):
        self.snaps: list[dict] = []
        self.low = None

    def step(self, P, rhs, t):
        L = rhs.gl * rhs.hn
        if P.order is not None:
            L = L[np.argsort(P.order, kind="stable")]
        self.low = L.copy() if self.low is None else np.minimum(self.low, L)

    def __call__(self, snap):
        snap["low"] = self.low.copy() if self.low is not None else snap["gl"] * snap["hn"]
        self.snaps.append(snap)


def _snapshots(scn, base=None):
    """Every output's snapshot (p_rel, normal depth, cos, active, the running minimum of the
    load) of a run of ``scn``."""
    scene = build_scene(scn, base)
    phys, num, P, choice = prepare(scn, scene)
    rec = _Floor()
    simulate(P, scene.terrain, scene.walls, phys, num, scn.scenario.end_time, scn.scenario.output_interval,
             on_output=rec)
    for s in rec.snaps:
        s["p_rel"] = s["pb_over_gh"] / phys.rho_b
        s["load"] = s["gl"] * s["hn"]
    return rec.snaps, choice


def _converging(p_rel, c_v, end=6.0, unloading="to_zero"):
    """A converging flow: a 1 m layer slides down a 30 deg incline onto a 10 m flat closed by a
    wall, where it stops and piles up (the nodes thicken up to several-fold)."""
    return load_scenario({
        "scenario": {"end_time": end, "output_interval": 0.2, "dimension": 1},
        "terrain": {"kind": "incline_to_flat", "slope_deg": 30.0, "length": 20.0, "flat_length": 10.0,
                    "transition_radius": 5.0, "cell": 0.1, "end_walls": True},
        "release": {"box": {"x": [2.0, 8.0], "thickness": 1.0}, "solid_fraction": 0.6, "p_rel": p_rel},
        "model": {"phases": 1, "rheology": {"law": "voellmy", "mu": 0.2, "xi": 500.0},
                  "pore_pressure": {"model": "cosine", "c_v": c_v, "unloading": unloading}},
        "numerics": {"fidelity": "screening", "stop_ke_fraction": 0.0},
    })


def test_undrained_column_follows_its_load_exactly():
    """c_v = 0, a release at p_rel = 0.5 in the converging flow: at every output and every node
    deeper than report.front_threshold, p_rel = 1 - L*(t) / L(t) with L*(t) = min(0.5 L(0),
    min_{s <= t} L(s)) (closed form (*) of the module docstring, the running minimum over every
    accepted state) within 1e-9. Both branches are exercised: the flow thickens (some node's
    load at least doubles) and the thinning front unloads some node below half its load (where
    Terzaghi's form would give p_rel < 0: it differs from (*) by up to 0.65 at 0.2 s)."""
    snaps, choice = _snapshots(_converging(0.5, 0.0))
    assert choice["pore_pressure"] == "cosine"
    L0 = snaps[0]["load"]
    thr = 0.01
    checked = 0
    grow = 1.0
    floored = 0
    for s in snaps:
        m = s["active"] & (s["hn"] > thr)
        star = np.minimum(0.5 * L0[m], s["low"][m])
        expect = 1.0 - star / s["load"][m]
        err = np.abs(s["p_rel"][m] - expect).max()
        assert err < 1e-9, f"t = {s['t']:.2f} s: |p_rel - closed form| = {err:.3g}"
        assert s["p_rel"][m].min() >= 0.0
        grow = max(grow, float((s["load"][m] / L0[m]).max()))
        floored += int((s["low"][m] < 0.5 * L0[m]).sum())
        checked += 1
    assert checked >= 25 and grow >= 2.0 and floored > 0, (checked, grow, floored)


def test_terzaghi_unloading_is_eq_4_63_taken_literally():
    """pore_pressure.unloading = "terzaghi", the same converging flow (c_v = 0, p_rel(0) = 0.5):
    p_rel = 1 - 0.5 L(0) / L(t) at every output and node deeper than report.front_threshold
    within 1e-9 (eq. 4.63 both ways, no running minimum), and it goes below zero where the front
    thins (down to -11.0 measured: the default's floor is what keeps p_rel >= 0)."""
    snaps, _ = _snapshots(_converging(0.5, 0.0, unloading="terzaghi"))
    L0 = snaps[0]["load"]
    lowest = 1.0
    for s in snaps:
        m = s["active"] & (s["hn"] > 0.01)
        err = float(np.abs(s["p_rel"][m] - (1.0 - 0.5 * L0[m] / s["load"][m])).max())
        assert err < 1e-9, f"t = {s['t']:.2f} s: |p_rel - closed form| = {err:.3g}"
        lowest = min(lowest, float(s["p_rel"][m].min()))
    assert len(snaps) >= 25 and lowest < -0.1, lowest


def _within_start_and_growth(snaps) -> float:
    """Asserts 0 <= p_rel <= 1.02 at every output for every node deeper than
    report.front_threshold (0.01 m); returns the largest growth of a node's load over its start."""
    L0 = snaps[0]["load"]
    grow = 1.0
    for s in snaps:
        m = s["active"] & (s["hn"] > 0.01)
        lo, hi = float(s["p_rel"][m].min()), float(s["p_rel"][m].max())
        assert 0.0 <= lo and hi <= 1.02, f"t = {s['t']:.2f} s: p_rel in [{lo:.4f}, {hi:.4f}]"
        grow = max(grow, float((s["load"][m] / L0[m]).max()))
    return grow


def test_converging_flow_keeps_p_rel_within_its_start():
    """Liquefied start (p_rel = 1), c_v = 0.05 m2/s (beta = pi^2 c_v / (4 h^2) = 0.12 1/s at the
    release's 1 m): 0 <= p_rel <= 1.02 at every output for every node deeper than
    report.front_threshold (0.01 m), while the nodes pile up against the wall (some node's load at
    least doubles, to 2.8x at 3.6 s), thin again as the wave runs back from the wall, and drain
    (the depth-weighted mean p_rel at the end below 0.9). (With Terzaghi's unloading below zero
    the thinning tail on the incline and the pile's rebound held p_rel down to -0.15 at 3 s and
    -0.36 at 6 s.)"""
    snaps, _ = _snapshots(_converging(1.0, 0.05))
    grow = _within_start_and_growth(snaps)
    assert len(snaps) >= 25 and grow >= 2.0
    last = snaps[-1]
    assert float(np.average(last["p_rel"][last["active"]], weights=last["hn"][last["active"]])) < 0.9


def _converging_2d(p_rel, c_v, end=6.0):
    """A 2D converging flow: a 0.5 m layer across a 16 m wide V channel (15 deg down x, a 4 m
    deep V cut, so 26.6 deg flanks) slides off the flanks into the thalweg and down onto the end
    wall at x = 30 m (side and end walls): the nodes converge laterally and then pile up."""
    return load_scenario({
        "scenario": {"end_time": end, "output_interval": 0.25, "dimension": 2},
        "terrain": {"kind": "channel", "slope_deg": 15.0, "length": 30.0, "width": 16.0, "channel_width": 16.0,
                    "channel_depth": 4.0, "cell": 0.25, "end_walls": True, "side_walls": True},
        "release": {"box": {"x": [2.0, 8.0], "y": [-7.0, 7.0], "thickness": 0.5}, "solid_fraction": 0.6,
                    "p_rel": p_rel},
        "model": {"phases": 1, "rheology": {"law": "voellmy", "mu": 0.15, "xi": 500.0},
                  "pore_pressure": {"model": "cosine", "c_v": c_v}},
        "numerics": {"fidelity": "screening", "stop_ke_fraction": 0.0},
    })


def test_converging_2d_flow_follows_the_undrained_closed_form():
    """2D converging flow (336 nodes), c_v = 0, a release at p_rel = 0.5: at every output and
    every node deeper than report.front_threshold, p_rel = 1 - L*(t) / L(t), L*(t) = min(0.5
    L(0), min_{s <= t} L(s)) (closed form (*)) within 1e-9, and 0 <= p_rel <= 1. The nodes
    converge into the thalweg and onto the wall (some node's load grows 4-fold or more: 9.8x
    measured) and the spreading flanks unload some below half their load (the floor of (*) is
    reached)."""
    snaps, choice = _snapshots(_converging_2d(0.5, 0.0))
    assert choice["pore_pressure"] == "cosine"
    L0 = snaps[0]["load"]
    grow, floored = 1.0, 0
    for s in snaps:
        m = s["active"] & (s["hn"] > 0.01)
        expect = 1.0 - np.minimum(0.5 * L0[m], s["low"][m]) / s["load"][m]
        err = float(np.abs(s["p_rel"][m] - expect).max())
        assert err < 1e-9, f"t = {s['t']:.2f} s: |p_rel - closed form| = {err:.3g}"
        assert 0.0 <= s["p_rel"][m].min() and s["p_rel"][m].max() <= 1.0
        grow = max(grow, float((s["load"][m] / L0[m]).max()))
        floored += int((s["low"][m] < 0.5 * L0[m]).sum())
    assert len(snaps) >= 20 and grow >= 4.0 and floored > 0, (len(snaps), grow, floored)


def test_converging_2d_flow_keeps_p_rel_within_its_start():
    """2D converging flow, liquefied start (p_rel = 1), c_v = 0.05 m2/s (beta = 0.49 1/s at the
    release's 0.5 m): 0 <= p_rel <= 1.02 at every output for every node deeper than
    report.front_threshold while the loads grow up to 8.9x, and the flow drains (the
    depth-weighted mean p_rel below 0.8 at the end: 0.60 measured). (With Terzaghi's unloading
    below zero the same run went down to p_rel = -1.16.)"""
    snaps, _ = _snapshots(_converging_2d(1.0, 0.05))
    grow = _within_start_and_growth(snaps)
    assert len(snaps) >= 20 and grow >= 4.0
    last = snaps[-1]
    a = last["active"]
    assert float(np.average(last["p_rel"][a], weights=last["hn"][a])) < 0.8


def _johnsons(end, c_v=None):
    d = read_toml(SCEN / "johnsons_landing_like.toml")
    d["numerics"]["fidelity"] = "screening"  # 180 nodes
    d["scenario"]["end_time"] = end
    d["scenario"]["output_interval"] = 1.0
    d["numerics"]["stop_ke_fraction"] = 0.0  # to end_time: the bound holds at rest too
    if c_v is not None:
        d["model"]["pore_pressure"]["c_v"] = c_v
    return load_scenario(d)


@pytest.mark.slow
def test_johnsons_landing_undrained_stays_liquefied():
    """Johnsons Landing-like scene (screening, 180 nodes, 60 s: the whole descent, the 70 deg
    bend and the bench), consolidation off (c_v = 0): p_rel = 1 within 1e-9
    at every output for every node deeper than report.front_threshold, by the closed form (*)
    with p_rel(0) = 1. (Before the height source followed the load, the same run gave p_rel from
    -34 to 185 at 48 s.)"""
    scn = _johnsons(60.0, c_v=0.0)
    snaps, choice = _snapshots(scn, SCEN)
    assert choice["pore_pressure"] == "cosine"
    thr = scn.report.front_threshold
    for s in snaps:
        m = s["active"] & (s["hn"] > thr)
        assert m.sum() > 50
        err = float(np.abs(s["p_rel"][m] - 1.0).max())
        assert err < 1e-9, f"t = {s['t']:.0f} s: |p_rel - 1| = {err:.3g}"
    assert len(snaps) >= 60


@pytest.mark.slow
def test_johnsons_landing_p_rel_stays_within_zero_and_one():
    """Johnsons Landing-like scene as shipped (quarter cosine, K = 7.8e-5 m/s, k_v = 4e7 Pa, so
    c_v = 0.318 m2/s; no permeable zone, no entrainment, no porosity term), screening (180
    nodes), 100 s: 0 <= p_rel <= 1.02 at every output for every node deeper than
    report.front_threshold, and the volume-weighted mean p_rel within [0, 1.02]. Measured: p_rel
    in [0, 0.973], the mean falls from 1 to 0.18 at 38 s and rises to 0.55 at 50 s where the
    flow lands on the bench (undrained loading, eq. 4.63), 0.36 at 100 s. (Before: 2.33 at 48 s
    with a node at 340 while the source was rho' g_n dh; then down to -7.9 at 42 s with
    Terzaghi's unloading below zero, a drained node crossing the steep face above the bench.)"""
    scn = _johnsons(100.0)
    snaps, _ = _snapshots(scn, SCEN)
    thr = scn.report.front_threshold
    for s in snaps:
        m = s["active"] & (s["hn"] > thr)
        lo, hi = float(s["p_rel"][m].min()), float(s["p_rel"][m].max())
        assert 0.0 <= lo and hi <= 1.02, f"t = {s['t']:.0f} s: p_rel in [{lo:.4f}, {hi:.4f}]"
        a = s["active"]
        mean = float(np.average(s["p_rel"][a], weights=s["hn"][a] / s["cos"][a]))
        assert 0.0 <= mean <= 1.02, f"t = {s['t']:.0f} s: mean p_rel {mean:.4f}"
    assert len(snaps) >= 100 and math.isclose(snaps[-1]["t"], 100.0)
