"""SPH-FD pore pressure inside full engine runs (issue 4): FD vs quarter-cosine on a static
layer, drainage over a permeable zone (eq. 5.2), the auto choice, and bad input."""

import math

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario
from engine.errors import ScenarioError
from engine.scene import build_scene
from engine.solver import simulate


def _layer(model, permeable=None, c_v=0.05, end=3.0, nz=41, h=1.0, initial="cosine"):
    """A static 1D layer 20 m long held by end walls on flat ground (it cannot flow); the FD
    columns start from the quarter cosine here (the comparisons below are with the cosine
    model; tests/verification/test_fd_initial_profile.py covers the linear default)."""
    zones = {}
    if permeable is not None:
        zones["permeable"] = [{"x": permeable, "y": [-1.0, 1.0]}]
    return load_scenario({
        "scenario": {"end_time": end, "output_interval": end / 6, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 0.0, "length": 20.0, "cell": 0.25, "end_walls": True},
        "release": {"box": {"x": [0.0, 20.0], "thickness": h}, "solid_fraction": 0.6, "p_rel": 1.0},
        "zones": zones,
        "material": {"rho_s": 2750.0, "rho_w": 1000.0},
        "model": {"phases": 1, "rheology": {"law": "frictional", "phi_deg": 30.0},
                  "pore_pressure": {"model": model, "c_v": c_v, "k_v": 1e6, "nz": nz,
                                    "initial_profile": initial}},
        "numerics": {"spacing": 0.5, "stop_ke_fraction": 0.0},
    })


def _run(scn, record):
    scene = build_scene(scn, None)
    phys, num, P, choice = api.prepare(scn, scene)
    out = []

    def on_output(s):
        out.append((s["t"], s["pb"].copy(), s["hn"].copy(), None if s["p_column"] is None else s["p_column"].copy()))

    simulate(P, scene.terrain, scene.walls, phys, num, scn.scenario.end_time, scn.scenario.output_interval,
             on_output=on_output)
    return out, choice, scene


def test_fd_matches_cosine_on_static_layer():
    """Closed form: with a cosine start and an impermeable base, the basal excess of both
    models decays as exp(-beta t), beta = pi^2 c_v / (4 h^2); FD and quarter-cosine basal values
    agree within 1 % over three e-folds (beta t = 3 at t = 3 s for c_v = 0.405, h = 1)."""
    c_v = 4 * 1.0 / math.pi ** 2  # beta = 1 / s
    fd, ch_fd, _ = _run(_layer("fd", c_v=c_v), None)
    co, ch_co, _ = _run(_layer("cosine", c_v=c_v), None)
    assert ch_fd["pore_pressure"] == "fd" and ch_co["pore_pressure"] == "cosine"
    mid = slice(10, 30)  # interior nodes away from the walls
    p0 = fd[0][1][mid].mean()
    for (t, pf, _hf, _), (_, pc, hc, _) in zip(fd[1:], co[1:], strict=True):
        a, b = pf[mid].mean(), pc[mid].mean()
        assert abs(a - b) <= 0.01 * p0, (t, a, b)
        beta = math.pi ** 2 * c_v / (4 * hc[mid].mean() ** 2)
        assert abs(b - p0 * math.exp(-beta * t)) <= 0.01 * p0


def test_permeable_zone_drains_the_base_not_the_body():
    """Over a permeable zone the total basal pore pressure vanishes: the basal excess tends to
    -rho_w g h (eq. 5.2), i.e. p_rel = -rho_w/(rho - rho_w) = -0.952 for rho = 2050, while the
    body of the column (mid-depth) stays near its liquefied value for small c_v t / h^2; outside
    the zone the base keeps its excess."""
    scn = _layer("fd", permeable=[8.0, 12.0], c_v=1e-3, end=1.0)
    out, choice, scene = _run(scn, None)
    t, pb, h, col = out[-1]
    x = np.linspace(0.25, 19.75, pb.size)
    on = (x > 9.0) & (x < 11.0)
    off = (x < 6.0) & (x > 1.0)
    rho = 0.6 * 2750 + 0.4 * 1000
    rho_p = rho - 1000.0
    p_rel = pb / (rho_p * 9.81 * h)
    assert np.all(np.abs(p_rel[on] - (-1000.0 / rho_p)) < 0.01)
    assert np.all(p_rel[off] > 0.9)
    k_mid = col.shape[1] // 2
    # mid-depth of a drained column: still most of its initial cos(pi/4) = 0.707 of rho' g h
    p_mid_rel = col[on, k_mid] / (rho_p * 9.81 * h[on])
    assert np.all(p_mid_rel > 0.5)


def test_auto_choice_of_pore_pressure():
    """auto: FD where there are permeable zones, quarter-cosine otherwise, none for a dry mass."""
    base = {"scenario": {"end_time": 1.0, "dimension": 1},
            "terrain": {"kind": "plane", "slope_deg": 10.0, "length": 50.0},
            "release": {"box": {"x": [5.0, 10.0], "thickness": 1.0}, "p_rel": 1.0},
            "model": {"pore_pressure": {"model": "auto", "k_v": 1e6, "K": 1e-5}}}
    i = api.inspect(load_scenario(base))
    assert i["model"]["pore_pressure"] == "cosine"
    with_zone = dict(base, zones={"permeable": [{"x": [20.0, 25.0]}]})
    i = api.inspect(load_scenario(with_zone))
    assert i["model"]["pore_pressure"] == "fd" and "permeable" in i["model"]["pore_pressure_reason"]
    dry = {**base, "release": {"box": {"x": [5.0, 10.0], "thickness": 1.0}, "p_rel": 0.0},
           "model": {"pore_pressure": {"model": "auto"}}}
    assert api.inspect(load_scenario(dry))["model"]["pore_pressure"] == "none"


@pytest.mark.parametrize("pp,field", [
    ({"model": "fd", "nz": 2}, "model.pore_pressure.nz"),
    ({"model": "fd", "c_v": -1.0}, "model.pore_pressure.c_v"),
    ({"model": "fd", "k_v": -1.0}, "model.pore_pressure.k_v"),
    ({"model": "fd", "K": 0.0}, "model.pore_pressure.K"),
])
def test_bad_pore_pressure_input(pp, field):
    with pytest.raises(ScenarioError) as e:
        load_scenario({"scenario": {"end_time": 1.0}, "terrain": {"kind": "plane"},
                       "release": {"box": {"x": [1.0, 5.0], "thickness": 1.0}},
                       "model": {"pore_pressure": pp}})
    assert e.value.field == field


def test_permeable_zone_off_the_dtm():
    scn = load_scenario({"scenario": {"end_time": 1.0, "dimension": 1},
                         "terrain": {"kind": "plane", "length": 50.0},
                         "release": {"box": {"x": [1.0, 5.0], "thickness": 1.0}},
                         "zones": {"permeable": [{"x": [100.0, 120.0]}]}})
    with pytest.raises(ScenarioError) as e:
        api.inspect(scn)
    assert e.value.field.startswith("zones.permeable")
