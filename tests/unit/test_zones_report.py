"""``report.zones``: summary.json's volumes, speeds and areas per zone id of a zone raster
(engine/products.py ``zones_report``), and the errors of a zone raster that cannot be one."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio

from engine import api, io
from engine.config import load_scenario
from engine.errors import InputRasterError, ScenarioError
from engine.scene import build_scene, load_terrain

# a dry one-phase Voellmy slide on a generated 30 deg incline onto a flat, no erosion: the
# deposit is the release's volume moved downslope
BASE = {
    "scenario": {"name": "zones", "end_time": 12.0, "output_interval": 1.0, "dimension": 2},
    "terrain": {"kind": "incline_to_flat", "slope_deg": 30.0, "length": 40.0, "flat_length": 60.0, "width": 24.0,
                "cell": 2.0, "side_walls": True},
    "release": {"box": {"x": [4.0, 14.0], "y": [-5.0, 5.0], "thickness": 2.0}, "solid_fraction": 1.0},
    "model": {"phases": 1, "rheology": {"law": "voellmy", "mu": 0.3, "xi": 1000.0},
              "pore_pressure": {"model": "none"}},
    "numerics": {"fidelity": "screening", "particles": 100},
    "report": {"quicklook": False, "snapshots": False},
}


def _scenario(zones: str | None, **report) -> dict:
    d = json.loads(json.dumps(BASE))
    if zones is not None:
        d["report"]["zones"] = zones
    d["report"].update(report)
    return d


def _zone_raster(path, ids_of, nodata=None):
    """A zone raster on the generated terrain's own grid and CRS: ids_of(X, Y) -> ids."""
    ter = load_terrain(load_scenario(_scenario(None)), None)
    xs, ys = ter.cell_centres()
    X, Y = np.meshgrid(xs, ys)
    io.write_geotiff(path, ids_of(X, Y).astype(np.float64), ter, nodata=nodata if nodata is not None else -9999.0)
    return ter


def _run(tmp_path, zones_file, name="out"):
    scn = load_scenario(_scenario(str(zones_file)))
    return api.run(scn, tmp_path, tmp_path / name), tmp_path / name


def _read(path):
    with rasterio.open(path) as ds:
        return ds.read(1, masked=True).filled(np.nan)[::-1]  # south-up, as the engine's grids


def test_zones_add_up_to_the_deposit_and_the_release(tmp_path):
    """Dry, one phase, no erosion (the deposit is the release moved): the zones' deposit volumes
    and the outside's add up to the deposit raster's volume exactly (to 1e-9, one sum split in
    parts) and that volume equals the released volume within 3 % (the gridding's cell
    quadrature, engine/gridding.py, on 2 m cells); the zones' release volumes add up to
    volume_initial_m3 to 1e-12. Zones: 1 the incline's upper half, 2 the lower incline and the
    first 20 m of the flat, 0 (outside) the rest."""
    _zone_raster(tmp_path / "z.tif", lambda X, Y: np.where(X < 20.0, 1, np.where(X < 60.0, 2, 0)))
    summ, out = _run(tmp_path, "z.tif")
    z = summ["zones"]
    assert set(z["by_id"]) == {"1", "2"}
    parts = [v["deposit_volume_m3"] for v in z["by_id"].values()] + [z["outside"]["deposit_volume_m3"]]
    assert math.isclose(sum(parts), z["deposit_volume_m3"], rel_tol=1e-9)
    v0 = summ["volume_initial_m3"]
    assert abs(z["deposit_volume_m3"] / v0 - 1.0) < 0.03, (z["deposit_volume_m3"], v0)
    rel = [v["release_volume_m3"] for v in z["by_id"].values()] + [z["outside"]["release_volume_m3"]]
    assert math.isclose(sum(rel), v0, rel_tol=1e-12)
    assert math.isclose(z["by_id"]["1"]["release_volume_m3"], v0, rel_tol=1e-12)  # the release lies in zone 1
    assert z["by_id"]["2"]["deposit_volume_m3"] > 0.0 and z["by_id"]["1"]["max_speed_ms"] > 1.0


def test_zones_split_against_the_written_rasters(tmp_path):
    """A zone raster that halves the DTM across the slope (y < 0: id 7, y >= 0: id 3) and
    leaves a nodata strip at the far end (outside): each zone's deposit volume is the sum over
    its cells of deposit_depth.tif / cos(theta) x dx dy (cos from the DTM's slope, 1 / sqrt(1 +
    z_x^2 + z_y^2)), its peak speed max_speed.tif's largest value there, its area reached the
    cells of max_depth.tif above front_threshold, each computed here from the written rasters
    (to 1e-6 relative: float32 against float64); the release volumes are the released nodes'
    in the cells of either zone."""
    ter = _zone_raster(tmp_path / "z.tif", lambda X, Y: np.where(X > 90.0, -1, np.where(Y < 0.0, 7, 3)), nodata=-1)
    summ, out = _run(tmp_path, "z.tif")
    dep, mx, sp = _read(out / "deposit_depth.tif"), _read(out / "max_depth.tif"), _read(out / "max_speed.tif")
    xs, ys = ter.cell_centres()
    X, Y = np.meshgrid(xs, ys)
    cos = 1.0 / np.sqrt(1.0 + ter.derivs[1] ** 2 + ter.derivs[2] ** 2)
    cell = ter.dx * ter.dy
    thr = summ["front_threshold_m"]
    masks = {"7": (X <= 90.0) & (Y < 0.0), "3": (X <= 90.0) & (Y >= 0.0)}
    z = summ["zones"]
    assert set(z["by_id"]) == set(masks)
    for k, m in masks.items():
        got = z["by_id"][k]
        assert math.isclose(got["deposit_volume_m3"], float(np.nansum(dep[m] / cos[m]) * cell), rel_tol=1e-6)
        assert math.isclose(got["max_speed_ms"], float(np.nanmax(sp[m])), rel_tol=1e-6)
        assert got["area_reached_m2"] == np.count_nonzero(mx[m] > thr) * cell
        assert got["area_m2"] == np.count_nonzero(m) * cell
    # the released nodes by the cell they lie in (row = floor((y - lower edge) / dy)): those in
    # the rows whose centre is below y = 0 are zone 7's (a node on a cell edge may count to
    # either side)
    sc = build_scene(load_scenario(_scenario("z.tif")), tmp_path)
    edge = ys[ys < 0.0].max() + 0.5 * ter.dy  # the upper edge of the last row of zone 7
    y = sc.x[:, 1]
    below, on = float(sc.vol[y < edge - 1e-9].sum()), float(sc.vol[np.abs(y - edge) <= 1e-9].sum())
    r7, r3 = (z["by_id"][k]["release_volume_m3"] for k in ("7", "3"))
    assert below - 1e-9 <= r7 <= below + on + 1e-9 and math.isclose(r7 + r3, summ["volume_initial_m3"], rel_tol=1e-12)
    far = X > 90.0
    assert math.isclose(z["outside"]["deposit_volume_m3"], float(np.nansum(dep[far] / cos[far]) * cell),
                        rel_tol=1e-6, abs_tol=1e-9)
    a, b = (z["by_id"][k]["deposit_volume_m3"] for k in ("7", "3"))
    assert a > 0 and b > 0 and math.isclose(a + b + z["outside"]["deposit_volume_m3"], z["deposit_volume_m3"],
                                            rel_tol=1e-9)


def test_zones_refused_naming_the_field(tmp_path):
    """No overlap (a raster 10 km away), fractional values (a depth raster), a vector file and a
    1D run are each refused with an error on report.zones."""
    ter = _zone_raster(tmp_path / "frac.tif", lambda X, Y: np.where(X < 50.0, 0.5, 1.0))
    far = load_terrain(load_scenario(_scenario(None)), None)
    far.x0 += 10_000.0
    io.write_geotiff(tmp_path / "far.tif", np.ones(ter.z.shape), far)
    (tmp_path / "zones.geojson").write_text('{"type": "FeatureCollection", "features": []}')
    for name, text in (("far.tif", "does not overlap"), ("frac.tif", "whole numbers"),
                       ("zones.geojson", "not a vector file")):
        with pytest.raises(InputRasterError, match=text) as e:
            api.inspect(load_scenario(_scenario(name)), tmp_path)
        assert e.value.field == "report.zones"
    d = _scenario("far.tif")
    d["scenario"]["dimension"] = 1
    with pytest.raises(ScenarioError, match="dimension = 2") as e:
        load_scenario(d)
    assert e.value.field == "report.zones"


def test_zones_is_an_input_path_key():
    """report.zones is one of the input file keys (service uploads are confined like the others)."""
    from engine.config import INPUT_PATH_KEYS, input_paths

    assert ("report", "zones") in INPUT_PATH_KEYS
    assert ("report.zones", "z.tif") in input_paths(load_scenario(_scenario("z.tif")))
