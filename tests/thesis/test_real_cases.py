"""The real cases' stand-ins (thesis 5.4, 5.5) where a number can be bounded honestly; the
rows of docs/validation.md that are not met are reported there (benchmarks/validation.py
--real-cases), not asserted here.

Johnsons Landing-like (scenarios/johnsons_landing_like.toml, one phase as shipped, screening:
180 nodes, to 40 s, when the flow lies in all three zones): summary.json's zones report adds up (the zones and the outside to the
deposit raster exactly; the raster to the nodes' volume within the gridding's quadrature) and
the whole release lies in the upper channel (zone 1); the thesis's channel obstruction at the
start of the bend (johnsons_landing_like_thesis.toml's wall) keeps deposit in the upper
channel, where without it none stays (a 32 deg channel under a 30 deg friction angle).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from engine import api
from engine.config import load_scenario, read_toml

SCEN = Path(__file__).resolve().parent.parent.parent / "scenarios"


def _johnsons(tmp_path, name, walls=None, fidelity="screening", end_time=None):
    d = read_toml(SCEN / "johnsons_landing_like.toml")
    d["numerics"]["fidelity"] = fidelity
    if end_time is not None:
        d["scenario"]["end_time"] = end_time
    d["report"].update({"quicklook": False, "snapshots": False})
    if walls is not None:
        d.setdefault("zones", {})["walls"] = walls
    return api.run(load_scenario(d), SCEN, tmp_path / name)


def test_johnsons_zones_add_up(tmp_path):
    """Zones 1 / 2 / 3 and outside add up to the deposit raster's volume to 1e-9 (one sum in
    parts), that volume is the nodes' final volume within 3 % (cell quadrature on 10 m cells,
    engine/gridding.py), the release volumes add up to volume_initial_m3 to 1e-12 and all of it
    lies in zone 1 (the release is the head of the upper channel, make_standins.py)."""
    s = _johnsons(tmp_path, "as_shipped", end_time=40.0)
    z = s["zones"]
    assert set(z["by_id"]) == {"1", "2", "3"}
    assert all(v["deposit_volume_m3"] > 0.05 * s["volume_initial_m3"] for v in z["by_id"].values())
    dep = [v["deposit_volume_m3"] for v in z["by_id"].values()] + [z["outside"]["deposit_volume_m3"]]
    assert math.isclose(sum(dep), z["deposit_volume_m3"], rel_tol=1e-9)
    assert abs(z["deposit_volume_m3"] / s["volume_final_m3"] - 1.0) < 0.03
    rel = [v["release_volume_m3"] for v in z["by_id"].values()] + [z["outside"]["release_volume_m3"]]
    assert math.isclose(sum(rel), s["volume_initial_m3"], rel_tol=1e-12)
    assert math.isclose(z["by_id"]["1"]["release_volume_m3"], s["volume_initial_m3"], rel_tol=1e-12)
    for v in z["by_id"].values():
        assert 0.0 <= v["area_reached_m2"] <= v["area_m2"] and v["max_speed_ms"] <= s["max_speed_ms"] + 1e-9


@pytest.mark.slow
def test_johnsons_obstruction_keeps_deposit_in_the_upper_channel(tmp_path):
    """One phase as shipped, at its standard fidelity (720 nodes, 5 m): without the obstruction
    the upper channel (zone 1) keeps less than 1 % of the release (measured 0); with the wall of
    johnsons_landing_like_thesis.toml (the thesis's "channel obstruction at the beginning of the
    sharp bend", Figure 5-23) more than 10 % stays there (measured 64,746 of 317,910 m3, 20 %;
    the thesis's own run keeps 148,500 of ~320,000 m3, 46 %: reported in docs/validation.md, not
    bounded here), and no node is thrown off (the peak speed stays below 100 m/s, measured 72;
    measured 59,884 m3 and 72.1 m/s with the curvature limit r_c >= h of engine/rhs.py, 64,538
    and 72.1 before it). At screening, 180 nodes at 14 m, it runs at standard: the 60 m/s flow
    piles against the wall (depths of 90-190 m, the stagnation head v^2 / 2g = 180 m) and
    leaves past both ends along the wall's line; the north jet climbs the valley side to the
    DTM's edge, 210 m past the wall's end, and 14,170 m3 leave there (23,321 before the limit),
    over 1 % of the release. Before the limit the south jet also reached the stand-in's 190 m
    step at the bend centre, where the curvature term fed itself and threw nodes to 442 m/s
    (88 m/s with it); the wall itself made no energy (each node's v^2/2 + g Z, read at 60
    steps over 0-28 s, stayed below its start from 8 s on, through the impact at 17-25 s).
    Those figures are on the earlier, seamed stand-in; on the seamless one (make_standins.py,
    tests/unit/test_standin_terrain.py) the wall keeps 55,201 of 317,926 m3 (17 %) in zone 1, the
    peak is 72.1 m/s and nothing leaves the DTM; without the wall zone 1 keeps 0."""
    wall = read_toml(SCEN / "johnsons_landing_like_thesis.toml")["zones"]["walls"]
    free = _johnsons(tmp_path, "free", fidelity="standard")
    held = _johnsons(tmp_path, "wall", wall, fidelity="standard")
    v0 = free["volume_initial_m3"]
    assert free["zones"]["by_id"]["1"]["deposit_volume_m3"] < 0.01 * v0
    assert held["zones"]["by_id"]["1"]["deposit_volume_m3"] > 0.10 * v0
    assert held["max_speed_ms"] < 100.0 and held["volume_left_domain_m3"] < 0.01 * v0


@pytest.mark.slow
def test_yu_tung_front_from_4_to_13_s():
    """Yu Tung Road-like as shipped (Perzyna solid, quarter cosine, Hungr E_s = 0.001: thesis
    5.4), screening (140 nodes), to 14 s: the front (largest x of the cells deeper than
    front_threshold; the stand-in's channel runs along +x) advances from 4 to 13 s at a mean
    speed within 15 % of the 27.8 m/s of the thesis's own positions (100 m at 4 s, 350 m at 13 s,
    5.4.3). Measured 25.3 m/s (25.1 at standard, 560 nodes). The thesis's quoted front speeds
    (12 and 17 m/s at those times) are not consistent with its positions; the engine's 18 / 28 /
    17 m/s at 4 / 13 / 23 s are reported in docs/validation.md, not asserted."""
    d = read_toml(SCEN / "yu_tung_road_like.toml")
    d["numerics"]["fidelity"] = "screening"
    d["scenario"]["end_time"] = 14.0
    scene, rec, res, _ = api.simulate_scenario(load_scenario(d), SCEN)
    x = {round(r["t"], 6): r["front_x"] for r in rec.rows}
    v = (x[13.0] - x[4.0]) / 9.0
    assert abs(v / ((350.0 - 100.0) / 9.0) - 1.0) < 0.15, v
