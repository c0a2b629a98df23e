"""Calibration (issue 11): --vary parsing and checks before any member runs, seeded Latin
hypercube and grid sampling, the products of a small calibration, and the verification: an
"observed" footprint made by a run at known mu on the shipped Yu Tung Road-like DTM, recovered
from a wide range."""

from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from engine.calibrate import Vary, parse_vary, sample
from engine.cli import main
from engine.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "scenarios" / "data"

PLANE = """
[scenario]
name = "cal"
end_time = 20.0
output_interval = 1.0
dimension = 2
[terrain]
kind = "incline_to_flat"
slope_deg = 30.0
length = 60.0
flat_length = 80.0
width = 20.0
cell = 2.0
side_walls = true
[release]
box = { x = [5.0, 15.0], y = [-5.0, 5.0], thickness = 2.0 }
[model]
rheology = { law = "voellmy", phi_deg = 20.0, xi = 500.0 }
pore_pressure = { model = "none" }
[numerics]
fidelity = "screening"
particles = 100
[report]
quicklook = false
snapshots = false
"""


def test_parse_vary():
    v = parse_vary("model.rheology.mu=0.1:0.4")
    assert (v.key, v.low, v.high, v.values) == ("model.rheology.mu", 0.1, 0.4, None)
    v = parse_vary("model.rheology.xi=200,500,1000")
    assert v.values == [200.0, 500.0, 1000.0] and not v.is_range
    for bad in ("model.rheology.mu", "model.rheology.mu=0.4:0.1", "model.rheology.mu=a:b", "=1,2",
                "model.rheology.mu=0.1:nan"):
        with pytest.raises(ScenarioError) as e:
            parse_vary(bad)
        assert e.value.field.startswith("--vary")


def test_latin_hypercube_is_stratified_and_seeded():
    vs = [Vary("a", 0.0, 1.0), Vary("b", 10.0, 20.0), Vary("c", values=[1.0, 2.0, 3.0, 4.0])]
    p = sample(vs, 8, "lhs", seed=3)
    assert p == sample(vs, 8, "lhs", seed=3) and p != sample(vs, 8, "lhs", seed=4)
    # one point in each eighth of every range; every value of the list twice
    assert sorted(int(x["a"] * 8) for x in p) == list(range(8))
    assert sorted(int((x["b"] - 10.0) / 10.0 * 8) for x in p) == list(range(8))
    assert sorted(x["c"] for x in p) == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0]
    g = sample([Vary("a", 0.0, 1.0), Vary("c", values=[5.0, 6.0])], 3, "grid", seed=0)
    assert [(x["a"], x["c"]) for x in g] == [(0.0, 5.0), (0.0, 6.0), (0.5, 5.0), (0.5, 6.0), (1.0, 5.0), (1.0, 6.0)]


def _observed(tmp_path: Path) -> Path:
    """A footprint polygon on the flat part of the generated terrain (EPSG:32633 coordinates)."""
    import shapely
    from pyogrio.raw import write

    p = tmp_path / "obs.gpkg"
    write(p, np.array([shapely.to_wkb(shapely.box(0.0, -10.0, 75.0, 10.0))], dtype=object), field_data=[],
          fields=[], geometry_type="Polygon", crs="EPSG:32633", driver="GPKG", layer="deposit")
    return p


@pytest.mark.parametrize("vary,field,words", [
    ("model.rheology.mu=0.1:12", "--vary model.rheology.mu", ["12"]),
    ("model.rheology.xi=-5,500", "--vary model.rheology.xi", ["-5"]),
    ("model.rheology.banana=1:2", "--vary model.rheology.banana", []),
    ("scenario.name=1,2", "--vary scenario.name", []),
    ("numerics.kernel=1,2", "--vary numerics.kernel", []),
    ("terrain.width", "--vary terrain.width", ["KEY=LOW:HIGH"]),
])
def test_calibrate_bad_vary_refused_before_any_member(tmp_path, capsys, vary, field, words):
    (tmp_path / "s.toml").write_text(PLANE)
    obs = _observed(tmp_path)
    out = tmp_path / "cal"
    rc = main(["calibrate", str(tmp_path / "s.toml"), "--observed", str(obs), "--vary", vary, "--samples", "2",
               "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith(f"error: [{field}]"), err
    for w in words:
        assert w in err
    assert not out.exists()


def test_calibrate_bad_observed_refused_before_any_member(tmp_path, capsys):
    import shapely
    from pyogrio.raw import write

    (tmp_path / "s.toml").write_text(PLANE)
    far = tmp_path / "far.fgb"
    write(far, np.array([shapely.to_wkb(shapely.box(5000.0, 0.0, 5010.0, 10.0))], dtype=object), field_data=[],
          fields=[], geometry_type="Polygon", crs="EPSG:32633", driver="FlatGeobuf")
    for args, field in ((["--observed", str(far)], "observed.polygon"),
                        ([], "--observed"),
                        (["--observed", str(_observed(tmp_path)), "--workers", "0"], "--workers")):
        rc = main(["calibrate", str(tmp_path / "s.toml"), *args, "--vary", "model.rheology.xi=200,500",
                   "--out", str(tmp_path / "cal"), "--quiet", "--sampling", "grid"])
        err = capsys.readouterr().err
        assert rc == 2 and err.startswith(f"error: [{field}]"), err
        assert not (tmp_path / "cal").exists()


def test_small_calibration_products(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(PLANE + '[observed]\nlayer = "deposit"\npolygon = "obs.gpkg"\n')
    _observed(tmp_path)
    out = tmp_path / "cal"
    rc = main(["calibrate", str(tmp_path / "s.toml"), "--vary", "model.rheology.mu=0.2:0.6",
               "--vary", "model.rheology.xi=300,900", "--samples", "3", "--seed", "1", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    res = json.loads(cap.out)
    lines = [ln for ln in cap.err.splitlines() if ln.startswith("progress: calibration:")]
    assert len(lines) == 3 and "3 / 3 members done, 0 failed" in lines[-1]
    rows = list(csv.DictReader(open(out / "calibration.csv")))
    assert len(rows) == 3 and all(r["status"] == "successful" for r in rows)
    assert {"member", "model.rheology.mu", "model.rheology.xi", "CSI", "D2PC", "FoC", "TP", "FP", "FN", "TN"} <= set(rows[0])
    mus = [float(r["model.rheology.mu"]) for r in rows]
    assert sorted(int((m - 0.2) / 0.4 * 3) for m in mus) == [0, 1, 2]
    csi = [float(r["CSI"]) for r in rows]
    b = int(np.argmax(csi))
    assert res["best_member"] == b and res["scores"]["CSI"] == pytest.approx(csi[b])
    # each member's own scores.json is the row's
    sc = json.loads((out / "members" / f"{b:03d}" / "scores.json").read_text())
    assert sc["CSI"] == pytest.approx(csi[b]) and sc["cells"]["TP"] == int(rows[b]["TP"])
    # best.toml: the scenario with the best parameters (phi_deg replaced by mu), paths rebased; it runs
    best = tomllib.loads((out / "best.toml").read_text())
    assert best["model"]["rheology"]["mu"] == pytest.approx(mus[b]) and "phi_deg" not in best["model"]["rheology"]
    assert (out / best["observed"]["polygon"]).resolve() == (tmp_path / "obs.gpkg").resolve()
    assert main(["run", str(out / "best.toml"), "--out", str(tmp_path / "again"), "--quiet"]) == 0
    again = json.loads((tmp_path / "again" / "scores.json").read_text())
    assert again["CSI"] == pytest.approx(csi[b])
    assert (out / "calibration.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_calibration_recovers_mu_on_the_yu_tung_like_dtm(tmp_path, capsys):
    """Observed = the affected area of a run at mu = 0.30, xi = 500 on the shipped DTM; calibrate
    mu over 0.1-0.4 (16 Latin hypercube members, 2 workers): mu within 0.02, runout within 2 %."""
    base = f"""
[scenario]
name = "yu-tung-like-voellmy"
end_time = 150.0
output_interval = 2.0
dimension = 2
[terrain]
dtm = "{DATA / 'yu_tung_like_dtm.tif'}"
[release]
raster = "{DATA / 'yu_tung_like_release.tif'}"
solid_fraction = 0.72
[model]
phases = 1
rheology = {{ law = "voellmy", mu = 0.30, xi = 500.0 }}
pore_pressure = {{ model = "none" }}
[numerics]
fidelity = "screening"
particles = 300
[report]
quicklook = false
snapshots = false
"""
    (tmp_path / "truth.toml").write_text(base)
    assert main(["run", str(tmp_path / "truth.toml"), "--out", str(tmp_path / "truth"), "--quiet"]) == 0
    truth = json.loads((tmp_path / "truth" / "summary.json").read_text())
    (tmp_path / "thalweg.geojson").write_text(json.dumps({
        "type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:2326"}},
        "features": [{"type": "Feature", "properties": {},
                      "geometry": {"type": "LineString", "coordinates": [[835000, 815088], [835650, 815088]]}}]}))
    (tmp_path / "cal.toml").write_text(base.replace("mu = 0.30", "mu = 0.20") + (
        '[observed]\nthreshold = 0.01\nthalweg = "thalweg.geojson"\ncorridor_width = 60.0\n'))
    capsys.readouterr()
    rc = main(["calibrate", str(tmp_path / "cal.toml"), "--observed", str(tmp_path / "truth" / "max_depth.tif"),
               "--vary", "model.rheology.mu=0.1:0.4", "--samples", "16", "--workers", "2",
               "--out", str(tmp_path / "cal"), "--quiet"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    res = json.loads(cap.out)
    assert res["failed"] == 0
    mu = res["parameters"]["model.rheology.mu"]
    assert abs(mu - 0.30) < 0.02, res
    best = json.loads((tmp_path / "cal" / "members" / f"{res['best_member']:03d}" / "summary.json").read_text())
    assert abs(best["runout_m"] - truth["runout_m"]) < 0.02 * truth["runout_m"], (best["runout_m"], truth["runout_m"])
    assert abs(res["scores"]["runout_difference_m"]) < 0.02 * res["scores"]["runout_observed_m"]
    print(json.dumps({"mu": mu, "mu_error": mu - 0.30, "runout_m": best["runout_m"], "truth_runout_m": truth["runout_m"],
                      "members_per_min": res["members_per_min"], "CSI": res["scores"]["CSI"]}))
