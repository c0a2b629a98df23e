"""Friction semantics a user of RAMMS or AvaFrame meets (issue 10 item 5):

* ``mu = 0`` and ``phi_deg = 0`` are allowed for frictional and Voellmy: a frictionless
  Voellmy block (mu 0, xi 1e12 m/s2) on a 20 deg plane accelerates at g sin(theta) along the
  bed, its interior speed after 1 s within 1 % of g sin(theta) t;
* ``summary.json`` and ``runout validate`` state the normal stress the basal laws act on:
  effective for a saturated mixture (rho' = rho - rho_w), total for a dry one
  (``solid_fraction = 1`` or ``material.saturated = false``);
* ``zones.erodible_depth`` and ``zones.permeable`` take a number, uniform over the DTM.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from engine import api
from engine.config import load_scenario


def _d(rheo, solid_fraction=1.0, saturated=None, zones=None, end=1.0):
    d = {
        "scenario": {"end_time": end, "output_interval": end, "dimension": 1},
        "terrain": {"kind": "plane", "slope_deg": 20.0, "length": 300.0, "cell": 0.5},
        "release": {"box": {"x": [20.0, 80.0], "thickness": 1.0}, "solid_fraction": solid_fraction},
        "model": {"phases": 1, "rheology": rheo, "pore_pressure": {"model": "none"}},
        "numerics": {"spacing": 0.5, "stop_ke_fraction": 0.0},
    }
    if saturated is not None:
        d["material"] = {"saturated": saturated}
    if zones:
        d["zones"] = zones
    return d


@pytest.mark.parametrize("rheo", [{"law": "frictional", "mu": 0.0}, {"law": "frictional", "phi_deg": 0.0},
                                  {"law": "voellmy", "mu": 0.0, "xi": 1e6}])
def test_zero_friction_is_allowed_and_frictionless(rheo):
    scn = load_scenario(_d(rheo))
    scene, rec, res, _ = api.simulate_scenario(scn)
    th = math.radians(20.0)
    x0 = scene.x[:, 0]
    mid = (x0 > 35.0) & (x0 < 65.0)  # interior: no pressure gradient
    speed = np.hypot(res.particles.v[mid, 0], res.particles.v[mid, 0] * math.tan(th))
    assert np.allclose(speed, 9.81 * math.sin(th) * 1.0, rtol=0.01)


@pytest.mark.parametrize("kw,stress", [({"solid_fraction": 0.6}, "effective"), ({"solid_fraction": 1.0}, "total"),
                                       ({"solid_fraction": 0.6, "saturated": False}, "total")])
def test_basal_stress_convention_is_stated(kw, stress, tmp_path):
    scn = load_scenario(_d({"law": "voellmy", "mu": 0.2, "xi": 500.0}, end=0.2, **kw))
    s = api.run(scn, None, tmp_path / "out")
    assert s["basal_stress"].startswith(stress)
    info = api.inspect(scn)
    assert info["material"]["saturated"] is (stress == "effective")
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["basal_stress"] == s["basal_stress"]


def test_validate_prints_saturated(tmp_path):
    import tomli_w

    p = tmp_path / "s.toml"
    p.write_text(tomli_w.dumps(_d({"law": "voellmy", "mu": 0.2, "xi": 500.0}, solid_fraction=0.6)))
    out = subprocess.run([sys.executable, "-m", "engine.cli", "validate", str(p)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert info["material"] == {"saturated": True, "basal_stress": "effective (saturated: rho' = rho - rho_w)"}


def test_uniform_zones_from_a_number():
    d = _d({"law": "voellmy", "mu": 0.2, "xi": 500.0}, end=3.0,
           zones={"erodible_depth": 0.05})
    d["model"]["erosion"] = {"law": "hungr", "E_s": 0.02}
    scn = load_scenario(d)
    scene, rec, res, _ = api.simulate_scenario(scn)
    ero = rec.erosion
    assert ero is not None and ero.volume_eroded > 0
    depth = ero.erosion_depth()
    assert depth.max() <= 0.05 * (1 + 1e-12) and (depth > 0).sum() > 10
    d2 = _d({"law": "voellmy", "mu": 0.2, "xi": 500.0}, solid_fraction=0.6, zones={"permeable": 1.0})
    d2["release"]["p_rel"] = 1.0
    d2["model"]["pore_pressure"] = {"model": "auto", "k_v": 1e6, "K": 1e-5}
    scn2 = load_scenario(d2)
    info = api.inspect(scn2)
    assert info["model"]["pore_pressure"] == "fd"
    from engine.scene import build_scene

    assert build_scene(scn2, None).drained.all()
    with pytest.raises(Exception) as ei:
        api.inspect(load_scenario(_d({"law": "voellmy", "mu": 0.2, "xi": 500.0}, zones={"erodible_depth": -1.0})))
    assert getattr(ei.value, "field", "") == "zones.erodible_depth"
