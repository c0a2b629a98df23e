"""Bed entrainment (issue 5): Hungr growth, a block entraining from rest, limits of the
erodible layer, and volume conservation (flow volume minus eroded bed)."""

import math

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario
from engine.errors import InputRasterError, ScenarioError
from engine.scene import build_scene
from engine.solver import simulate

G = 9.81


def _scn(law, slope=30.0, rheo=None, zone=(0.0, 400.0), depth=50.0, end=8.0, block=(20.0, 60.0), h=1.0):
    return load_scenario({
        "scenario": {"end_time": end, "output_interval": 0.1, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": slope, "length": 400.0, "cell": 0.5},
        "release": {"box": {"x": list(block), "thickness": h}, "solid_fraction": 1.0},
        "zones": {"erodible_depth": [{"x": list(zone), "thickness": depth}]},
        "model": {"phases": 1, "rheology": rheo or {"law": "frictional", "mu": 1e-9},
                  "pore_pressure": {"model": "none"}, "erosion": law, "curvature": False},
        "numerics": {"spacing": 0.5, "stop_ke_fraction": 0.0},
    })


def _run(scn):
    scene = build_scene(scn, None)
    phys, num, P, choice = api.prepare(scn, scene)
    ero = api.make_entrainment(scn, scene)
    rows = []

    def on_out(s):
        act = s["active"]
        M = s["vol"][act]
        rows.append({"t": s["t"], "V": float(M.sum()), "vbar": float((M * s["speed"][act]).sum() / M.sum()),
                     "x": s["x"][:, 0].copy(), "speed": s["speed"].copy(), "M": s["vol"].copy()})

    z0 = scene.terrain.z.copy()
    res = simulate(P, scene.terrain, scene.walls, phys, num, scn.scenario.end_time, scn.scenario.output_interval,
                   on_output=on_out, erosion=ero)
    return rows, ero, res, scene, z0


def test_hungr_volume_grows_exponentially_with_path_length():
    """Hungr (eq. 2.116-2.117): dV/dl = E_s V, so V = V0 exp(E_s l) with l the path length
    travelled (l = integral of the volume-weighted mean speed). E_s = 0.005 1/m; at l = 100 m
    V/V0 = 1.6487 (1000 m3 -> 1648.7 m3). Asserted within 3 % at every output time and at
    least 100 m of travel."""
    Es = 0.005
    rows, ero, res, scene, _ = _run(_scn({"law": "hungr", "E_s": Es}, rheo={"law": "voellmy", "mu": 0.3, "xi": 500.0},
                                         end=16.0))
    V0 = rows[0]["V"]
    t = np.array([r["t"] for r in rows])
    vb = np.array([r["vbar"] for r in rows])
    l = np.concatenate(([0.0], np.cumsum(0.5 * (vb[1:] + vb[:-1]) * np.diff(t))))
    V = np.array([r["V"] for r in rows])
    assert l[-1] > 100.0
    assert np.all(np.abs(V / (V0 * np.exp(Es * l)) - 1.0) < 0.03)
    k = np.searchsorted(l, 100.0)
    assert abs(V[k] / V0 / math.exp(Es * l[k]) - 1) < 0.03
    # conservation: flow volume minus eroded bed volume
    assert abs(V[-1] - ero.volume_eroded - V0) <= 1e-9 * V0


def test_block_entraining_from_rest():
    """Momentum with entrainment at rest on a frictionless plane: d(Mv)/dt = M a with
    dM/ds = E_s M gives v^2 = (a / E_s) (1 - exp(-2 E_s s)), a = g sin(theta), s the distance
    along the bed. Checked on the middle nodes of a long thin block within 2 %."""
    Es = 0.02
    th = math.radians(20.0)
    rows, ero, res, scene, _ = _run(_scn({"law": "hungr", "E_s": Es}, slope=20.0, end=6.0, block=(20.0, 120.0), h=0.2))
    a = G * math.sin(th)
    x0 = rows[0]["x"]
    mid = (x0 > 50.0) & (x0 < 90.0)
    for r in rows[10::10]:
        s = (r["x"][mid] - x0[mid]).mean() / math.cos(th)
        v = r["speed"][mid].mean()
        v_exact = math.sqrt(a / Es * (1.0 - math.exp(-2.0 * Es * s)))
        assert abs(v / v_exact - 1.0) < 0.02, (r["t"], v, v_exact)
    # without entrainment the same block would be faster: v^2 = 2 a s
    assert v < math.sqrt(2 * a * s) * 0.97


def test_nothing_erodes_outside_the_zone_or_below_its_depth():
    """Erosion only inside [zones] erodible_depth and never deeper than it."""
    depth = 0.05
    rows, ero, res, scene, z0 = _run(_scn({"law": "hungr", "E_s": 0.05}, zone=(80.0, 140.0), depth=depth, end=10.0))
    xs, _ = scene.terrain.cell_centres()
    dz = z0[0] - ero.terrain.z[0]  # the bed the flow ran on (the scene's DTM stays as it was)
    assert np.all(scene.terrain.z == z0)
    cos = math.cos(math.radians(30.0))
    outside = (xs < 79.5) | (xs > 140.5)
    assert np.all(dz[outside] == 0.0)
    assert dz.max() > 0.5 * depth / cos  # it did erode
    assert np.all(dz <= depth / cos * (1 + 1e-12))
    assert np.all(ero.erosion_depth() <= depth * (1 + 1e-12))
    V0 = rows[0]["V"]
    assert abs(rows[-1]["V"] - ero.volume_eroded - V0) <= 1e-9 * V0
    assert abs(ero.volume_eroded - dz.sum() * scene.terrain.dx) <= 1e-9 * V0


@pytest.mark.parametrize("law", [{"law": "egashira", "K": 0.01, "C_star": 0.6, "c": 0.5, "phi_deg": 30.0},
                                 {"law": "blanc", "K": 0.01}])
def test_other_laws_conserve_and_stay_in_the_layer(law):
    rows, ero, res, scene, z0 = _run(_scn(law, slope=35.0, depth=0.2, end=4.0))
    V0 = rows[0]["V"]
    assert ero.volume_eroded > 0
    assert abs(rows[-1]["V"] - ero.volume_eroded - V0) <= 1e-9 * V0
    assert np.all(ero.erosion_depth() <= 0.2 * (1 + 1e-12))


def test_bad_erosion_input():
    with pytest.raises(ScenarioError) as e:
        _scn({"law": "nope"})
    assert e.value.field == "model.erosion"
    scn = load_scenario({
        "scenario": {"end_time": 1.0, "dimension": 1}, "terrain": {"kind": "plane", "length": 50.0},
        "release": {"box": {"x": [1.0, 5.0], "thickness": 1.0}},
        "zones": {"erodible_depth": [{"x": [0.0, 50.0], "thickness": -1.0}]}})
    with pytest.raises(InputRasterError) as e:
        api.inspect(scn)
    assert e.value.field == "zones.erodible_depth"


def test_two_phase_entrainment_conserves_volume():
    """Two phases: the grains of the eroded bed join the solid nodes, its pore water the fluid
    nodes; solid + fluid volume minus the eroded bed volume stays the released volume (1e-9).
    The solids gain exactly (1 - n) E and the fluid n E (E the eroded bulk volume; water of a
    cell holding no fluid node goes to the nearest fluid node), both to 1e-9."""
    scn = load_scenario({
        "scenario": {"end_time": 3.0, "output_interval": 0.5, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 25.0, "length": 200.0, "cell": 0.5},
        "release": {"box": {"x": [10.0, 40.0], "thickness": 1.0}, "solid_fraction": 0.6},
        "zones": {"erodible_depth": [{"x": [0.0, 200.0], "thickness": 2.0}]},
        "material": {"rho_s": 2650.0, "rho_w": 1000.0},
        "model": {"phases": 2, "rheology": {"law": "voellmy", "mu": 0.2, "xi": 500.0},
                  "fluid_rheology": {"law": "newtonian", "mu": 0.001},
                  "interaction": {"law": "anderson_jackson", "V_T": 1e-3, "m": 1.0},
                  "pore_pressure": {"model": "none"}, "erosion": {"law": "hungr", "E_s": 0.01}},
        "numerics": {"spacing": 0.5, "stop_ke_fraction": 0.0},
    })
    scene, rec, res, _ = api.simulate_scenario(scn)
    P = res.particles
    ero = rec.erosion
    assert ero.volume_eroded > 0
    V0 = scene.vol.sum()
    assert abs(P.vol.sum() - ero.volume_eroded - V0) <= 1e-9 * V0
    Vs0 = 0.6 * V0
    Vw0 = 0.4 * V0
    Vs = P.vol[P.phase == 0].sum()
    Vw = P.vol[P.phase == 1].sum()
    E = ero.volume_eroded
    tol = 1e-9 * V0
    assert abs(Vs - Vs0 - 0.6 * E) <= tol
    assert abs(Vw - Vw0 - 0.4 * E) <= tol


@pytest.mark.parametrize("law", [{"law": "blanc", "K": 0.01}, {"law": "egashira", "phi_deg": 35.0,
                                                             "K": 0.1, "C_star": 0.6, "c": 0.3}])
def test_slope_laws_take_the_slope_along_the_flow(law):
    """The slope laws (Egashira eq. 2.118-2.119, Blanc eq. 2.120) take tan(theta) along the flow:
    a node moving down a 30 deg bed erodes, the same node moving up it does not (an adverse
    slope gives 0), and one moving across it sees a flat bed."""
    from engine.erosion import _demand
    from engine.erosion_laws import EROSION_LAWS
    from engine.law_params import EROSION

    p = EROSION.pack(EROSION.parse(law, "model.erosion"), 2650.0, 1000.0, G)
    lid = EROSION_LAWS[law["law"]].law_id
    tan30 = math.tan(math.radians(30.0))
    rates = []
    for v in ((5.0, 0.0), (-5.0, 0.0), (0.0, 5.0)):
        dv, cell, demand = np.zeros(1), np.zeros(1, np.int64), np.zeros(4)
        _demand(np.array([[1.0, 1.0]]), np.array([v]), np.array([1.0]), np.array([5.0]),
                np.array([[-tan30, 0.0]]), np.array([math.cos(math.radians(30.0))]), np.array([1.0]),
                np.array([True]), np.array([True]), lid, p, 0.1, 0.5, 0.5, 1.0, 1.0, 2, 2, cell, dv, demand)
        rates.append(dv[0])
    down, up, across = rates
    assert down > 0.0 and up == 0.0 and across == 0.0
