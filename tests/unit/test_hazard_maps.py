"""Peak pressure, intensity classes and the maps a reviewer reads (issue 19 item 3):
``max_pressure.tif`` (rho v^2, kPa), ``report.intensity`` -> ``intensity.tif``, the quicklook's
map panels, an ensemble's ``probability.png``."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import rasterio
from gisfiles import CELL, NX, NY, X0, Y0, dtm_array, scenario, write_raster

from engine.cli import main
from engine.config import IntensitySection, load_scenario
from engine.errors import ScenarioError
from engine.maps import INTENSITY_CLASSES, probability_figure, quicklook_figure
from engine.products import intensity_classes
from engine.terrain import Terrain


def test_max_pressure_is_rho_times_peak_speed_squared_and_intensity_follows(tmp_path, capsys):
    """A dry one-phase run (solid_fraction = 1: rho = rho_s, one constant) on the gisfiles plane
    with a nodata corner. Closed form: max_t(rho v^2) = rho (max_t v)^2, so max_pressure.tif =
    rho * max_speed.tif^2 / 1000 (kPa) cell by cell, to float32 rounding (rtol 1e-5: both files
    are float32). intensity.tif (report.intensity, by pressure at [3, 30] kPa) is uint8 with a
    colour table, 0 where max_depth <= front_threshold, 255 (nodata) on the DTM's nodata cells,
    and its classes those of intensity_classes on the written rasters."""
    z = dtm_array()
    z[:6, :8] = -9999.0  # a nodata corner, top left (north-up)
    write_raster(tmp_path / "dtm.tif", z)
    box = f"box = {{ x = [{X0 + 10}, {X0 + 20}], y = [{Y0 + 24}, {Y0 + 36}], thickness = 1.0 }}"
    extra = '[report]\nsnapshots = false\nintensity = { by = "pressure" }\n'
    p = scenario(tmp_path, "dtm.tif", box, extra=extra, end=3.0)
    p.write_text(p.read_text().replace("[release]", "[release]\nsolid_fraction = 1.0"))
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    scn = load_scenario(p)
    rho = scn.material.rho_s
    s = json.loads((out / "summary.json").read_text())
    assert s["pressure_density_kg_m3"]["value"] == pytest.approx(rho)
    with rasterio.open(out / "max_speed.tif") as ds:
        v = ds.read(1, masked=True)
    with rasterio.open(out / "max_pressure.tif") as ds:
        pk = ds.read(1, masked=True)
        assert "kPa" in ds.descriptions[0]
    with rasterio.open(out / "max_depth.tif") as ds:
        h = ds.read(1, masked=True)
    assert v.max() > 1.0  # the flow moved
    np.testing.assert_array_equal(pk.mask, v.mask)
    assert pk.mask[:6, :8].all()
    np.testing.assert_allclose(pk.filled(0), rho * v.filled(0).astype(np.float64) ** 2 / 1000.0, rtol=1e-5, atol=1e-9)
    assert s["max_pressure_kpa"] == pytest.approx(rho * s["max_speed_ms"] ** 2 / 1000.0, rel=1e-9)
    with rasterio.open(out / "intensity.tif") as ds:
        assert ds.dtypes[0] == "uint8" and ds.nodata == 255
        cmap = ds.colormap(1)
        c = ds.read(1)
    assert cmap[3][:3] == INTENSITY_CLASSES[3][1][:3] and cmap[1][:3] == INTENSITY_CLASSES[1][1][:3]
    assert (c[:6, :8] == 255).all()
    valid = ~h.mask
    want = intensity_classes(scn.report.intensity, h.filled(0), v.filled(0), pk.filled(0),
                             h.filled(0) > scn.report.front_threshold)
    # the class of a cell within float32 rounding of a threshold may differ: none is here
    assert not np.any(np.isclose(pk.filled(0), 3.0, rtol=1e-5) | np.isclose(pk.filled(0), 30.0, rtol=1e-5))
    np.testing.assert_array_equal(c[valid], want[valid])
    assert set(np.unique(c[valid])) >= {0, 3}
    assert (out / "quicklook.png").stat().st_size > 20_000


def test_intensity_classes_against_thresholds():
    """A hand-made grid: class 1 below the lower threshold, 2 from it (inclusive) below the upper,
    3 from the upper (inclusive); 0 where not reached, whatever the values; depth_speed takes the
    higher of the depth class and the depth x speed class."""
    p = np.array([[0.0, 2.999, 3.0, 29.99], [30.0, 500.0, 10.0, 1.0]])
    reached = np.array([[True, True, True, True], [True, True, False, True]])
    h = np.zeros_like(p)
    v = np.zeros_like(p)
    got = intensity_classes(IntensitySection(), h, v, p, reached)
    np.testing.assert_array_equal(got, [[1, 1, 2, 2], [3, 3, 0, 1]])
    custom = IntensitySection(pressure=(1.0, 10.0))
    np.testing.assert_array_equal(intensity_classes(custom, h, v, p, reached), [[1, 2, 2, 3], [3, 3, 0, 2]])
    # depth_speed at the Swiss 1997 defaults: h [0.5, 2] m, h v [0.5, 2] m2/s
    h = np.array([[0.1, 0.5, 2.0, 0.1], [0.3, 1.0, 3.0, 0.4]])
    v = np.array([[1.0, 0.1, 0.0, 10.0], [2.0, 2.5, 0.0, 1.0]])
    # h v:        0.1   0.05  0     1.0         0.6  2.5   0    0.4
    got = intensity_classes(IntensitySection(by="depth_speed"), h, v, np.zeros_like(h), reached)
    np.testing.assert_array_equal(got, [[1, 2, 3, 2], [2, 3, 0, 1]])


def test_intensity_thresholds_must_rise():
    base = tomllib.loads((Path(__file__).parents[2] / "scenarios" / "incline_voellmy.toml").read_text())
    with pytest.raises(ScenarioError, match=r"report\.intensity\.pressure"):
        load_scenario({**base, "report": {**base.get("report", {}), "intensity": {"pressure": [30, 3]}}})
    assert load_scenario({**base, "report": {**base.get("report", {}), "intensity": {}}}).report.intensity.pressure == (3.0, 30.0)
    one_d = tomllib.loads((Path(__file__).parents[2] / "scenarios" / "dam_break_1d.toml").read_text())
    with pytest.raises(ScenarioError, match=r"report\.intensity: an intensity map needs scenario\.dimension = 2"):
        load_scenario({**one_d, "report": {**one_d.get("report", {}), "intensity": {}}})


def _fake_run(intensity=None):
    """A Terrain (a plane, a nodata corner), a release box and peak grids of a radial flow, as
    quicklook_figure reads them from the scenario, scene and recorder."""
    ny, nx = 40, 60
    ter = Terrain(z=np.tile(np.linspace(100, 0, nx), (ny, 1)), x0=1000.5, y0=2000.5, dx=1.0, dy=1.0,
                  nodata_mask=np.zeros((ny, nx), bool))
    ter.nodata_mask[-8:, :10] = True
    yy, xx = np.mgrid[0:ny, 0:nx]
    r = np.hypot(xx - 25, yy - 20)
    depth = np.clip(2.0 - r / 8, 0, None)
    speed = np.where(depth > 0, 8.0 - r / 3, 0.0)
    release = np.where((abs(xx - 15) < 4) & (abs(yy - 20) < 4), 1.0, 0.0)
    scn = SimpleNamespace(report=SimpleNamespace(front_threshold=0.01, intensity=intensity),
                          scenario=SimpleNamespace(name="fake"))
    scene = SimpleNamespace(terrain=ter, release_grid=release)
    rec = SimpleNamespace(max_depth=depth, max_speed=speed)
    return scn, scene, rec, 2000.0 * speed ** 2 / 1000.0


def test_quicklook_has_the_three_maps_and_the_front(tmp_path):
    """Four panels: peak depth, peak speed, peak pressure (the intensity classes with
    report.intensity), front against time; the maps' colour bars name their units, the classes'
    legend names the thresholds; the view is cropped to the reached cells. The PNG (drawn
    through Pillow, engine.render) holds each map's class colours: the first class colours of
    the depth, speed and pressure bars, and the three intensity colours."""
    from PIL import Image

    from engine import render

    scn, scene, rec, pk = _fake_run()
    fig = quicklook_figure(scn, scene, rec, pk, None, ([0, 1], [0, 5]), None, {"runout_m": 12.0})
    axes = [a for a in fig.axes if a.title]
    assert [a.title for a in axes] == ["peak flow depth (black line: release)",
                                       "peak speed (black line: release)",
                                       "peak pressure rho v^2 (black line: release)", "front against time"]
    labels = {a.colorbar_label for a in fig.axes}
    assert {"peak flow depth (m)", "peak speed (m/s)", "peak pressure (kPa)"} <= labels
    assert [a.xlabel for a in axes[:3]] == ["easting (m)"] * 3 and axes[3].xlabel == "t (s)"
    assert axes[3].legend == ["front"]
    x0, x1 = axes[0].xlim
    assert x1 - x0 < 60.0  # cropped to the flow, not the whole 60 m grid
    assert fig.suptitle.startswith("fake: cells reached (peak depth > 0.01 m); straight-line runout 12 m")
    fig.save(tmp_path / "q.png")
    img = np.asarray(Image.open(tmp_path / "q.png").convert("RGB")).reshape(-1, 3)
    present = {tuple(c) for c in np.unique(img, axis=0)}
    for ax, name in zip(axes[:3], ("Blues", "YlOrRd", "magma_r"), strict=True):
        bar = np.round(render.colours(name, len(ax.levels) - 1)).astype(int)
        assert tuple(bar[0]) in present and tuple(bar[-1]) in present, (name, bar)
    sp = IntensitySection()
    scn, scene, rec, pk = _fake_run(sp)
    cls = intensity_classes(sp, rec.max_depth, rec.max_speed, pk, rec.max_depth > 0.01)
    fig = quicklook_figure(scn, scene, rec, pk, cls, ([0, 1], [0, 5]), None, {"runout_m": 12.0})
    axes = [a for a in fig.axes if a.title]
    assert axes[2].title == "intensity by peak pressure (black line: release)"
    assert axes[2].legend == ["low, p < 3 kPa", "medium, 3 <= p < 30 kPa", "high, p >= 30 kPa"]
    assert axes[2].colorbar_label == "intensity class"
    fig.save(tmp_path / "i.png")
    img = np.asarray(Image.open(tmp_path / "i.png").convert("RGB")).reshape(-1, 3)
    present = {tuple(c) for c in np.unique(img, axis=0)}
    assert all(INTENSITY_CLASSES[k][1][:3] in present for k in (1, 2, 3))  # the legend's swatches


def test_the_quicklook_colours_are_the_plotting_library_maps():
    """engine.render keeps anchor colours of the plotting library's Blues, YlOrRd, magma_r and
    plasma_r and interpolates them linearly: within 5/255 of the library's own maps at 201
    points, and at the class colours the maps use (0.1 ... 0.95)."""
    from matplotlib import colormaps

    from engine import render

    x = np.linspace(0, 1, 201)
    for name in ("Blues", "YlOrRd", "magma_r", "plasma_r"):
        ref = colormaps[name](x)[:, :3] * 255
        assert np.abs(render.cmap(name, x) - ref).max() < 5.0, name
        for n in (1, 3, 7):
            pos = np.linspace(0.1, 0.95, n) if n > 1 else [0.7]
            assert np.abs(render.colours(name, n) - colormaps[name](pos)[:, :3] * 255).max() < 5.0, (name, n)


def test_class_index_follows_the_levels():
    """A value v is in class k where levels[k] <= v < levels[k + 1]; below the first edge the
    first class, at or past the last edge the last class (as a classed colour bar with no
    extensions draws it); NaN none (-1)."""
    from engine.maps import class_index

    lv = [0.01, 0.1, 1.0, 2.0]
    g = np.array([0.0, 0.01, 0.05, 0.1, 1.5, 2.0, 9.0, np.nan])
    assert class_index(g, lv).tolist() == [0, 0, 0, 1, 2, 2, 2, -1]


def test_probability_map_of_an_ensemble(tmp_path):
    """The aggregate writes probability.png (one panel per exceedance raster) over the members'
    DTM hillshade, and lists it among its products."""
    from worker.aggregate import aggregate_ensemble, product_names
    from worker.ensembles import EnsembleSpec
    from worker.store import JobStore, write_json_atomic

    store = JobStore(tmp_path).ensure()
    tr = rasterio.transform.from_origin(X0, Y0 + NY * CELL, CELL, CELL)
    prof = dict(driver="GTiff", width=NX, height=NY, count=1, dtype="float32", crs="EPSG:31287", transform=tr)
    yy, xx = np.mgrid[0:NY, 0:NX]
    members = []
    for i in range(4):
        mid = f"{i:02d}" * 16
        d = store.job_dir(mid) / "outputs"
        d.mkdir(parents=True)
        (store.job_dir(mid) / "inputs").mkdir()
        write_raster(store.job_dir(mid) / "inputs" / "dtm.tif", dtm_array())
        a = np.clip(1.5 - np.hypot(xx - 20 - 4 * i, yy - 15) / 6, 0, None).astype("float32")
        for name, arr in (("max_depth.tif", a), ("max_speed.tif", 4 * a)):
            with rasterio.open(d / name, "w", **prof) as dst:
                dst.write(arr, 1)
        write_json_atomic(store.job_dir(mid) / "job.json", {"id": mid, "status": "successful"})
        members.append(mid)
    eid = "ee" * 16
    store.ensemble_dir(eid).mkdir(parents=True)
    spec = EnsembleSpec(base_job="ab" * 16, thresholds={"depth": [0.1, 1.0], "speed": [2.0]}).model_dump(mode="json")
    write_json_atomic(store.ensemble_dir(eid) / "ensemble.json",
                      {"id": eid, "status": "running", "members": members, "spec": spec})
    assert aggregate_ensemble(store, eid)["status"] == "successful"
    out = store.ensemble_dir(eid) / "outputs"
    assert "probability.png" in product_names(spec)
    assert (out / "probability.png").stat().st_size > 20_000
    panels = [(f"p{i}", np.full((5, 5), 0.5)) for i in range(3)]
    fig = probability_figure(panels, (0, 5, 0, 5), None, "t")
    assert [a.get_title() for a in fig.axes if a.get_visible() and a.get_title()] == ["p0", "p1", "p2"]


def test_nice_levels_past_the_series_top():
    """A peak above the 1-2-5 series' top (5e4: a run with a node at ~1000 m/s has 3.7e6 kPa)
    gets the next power of ten as its top edge instead of failing the quicklook (StopIteration
    ended such a run after its simulation, with no product written)."""
    from engine.maps import nice_levels

    lv = nice_levels(3.7e6, fixed=(3.0, 30.0))
    assert lv[0] == 0.0 and lv[-1] == 1.0e7 and lv == sorted(lv)
    assert nice_levels(40.0, fixed=(3.0, 30.0))[-1] == 50.0  # inside the series: as before
