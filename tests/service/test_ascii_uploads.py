"""The service reads what the CLI reads (issue 19, item 6): an ESRI ASCII grid DTM with its
``.prj`` as a second part or zipped with it is accepted, opened by the AAIGrid driver only, and
refused with the CLI's own message where its ``.prj`` is missing; the scenario may be the TOML
file the CLI runs, its file keys matched to the uploads by file name."""

from __future__ import annotations

import io
import json
import math
import zipfile

import numpy as np
import pytest
import svc_rasters as R
from rasterio.crs import CRS

from worker.settings import Settings


def _asc_text() -> bytes:
    """The DTM of ``R.write_dtm`` (a 25 degree plane, 60 x 30 cells of 2 m) as ESRI ASCII."""
    x = (np.arange(R.NX) + 0.5) * R.CELL
    z = 500.0 - x * math.tan(math.radians(25.0))
    head = (f"ncols {R.NX}\nnrows {R.NY}\nxllcorner {R.X0}\nyllcorner {R.Y0 - R.NY * R.CELL}\n"
            f"cellsize {R.CELL}\nNODATA_value -9999\n")
    row = " ".join(f"{v:.4f}" for v in z)
    return (head + "\n".join([row] * R.NY) + "\n").encode()


PRJ = CRS.from_string(R.CRS).to_wkt(version="WKT1_ESRI").encode()


@pytest.fixture()
def api(tmp_path):
    from fastapi.testclient import TestClient

    from service.app import create_app

    s = Settings(job_store=tmp_path / "store", api_keys="north=k", local=True, beat_tick_s=60)
    with TestClient(create_app(s), headers={"X-API-Key": "k"}) as c:
        yield c, tmp_path


def _post(c, tmp_path, files: dict, scenario: str | None = None):
    files = {"release": ("rel.tif", R.write_release(tmp_path / "rel.tif").read_bytes()), **files}
    return c.post("/v1/jobs", files=files, data={"scenario": scenario or json.dumps(R.SCENARIO)})


def _record(tmp_path, r) -> dict:
    """The job record the store keeps for the answer ``r``."""
    return json.loads(next((tmp_path / "store").rglob(f"{r.json()['id']}/job.json")).read_text())


def _zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def test_asc_with_prj_as_two_parts_or_zipped_is_read_as_the_geotiff(api):
    c, tmp = api
    tif = _post(c, tmp, {"dtm": ("dem.tif", R.write_dtm(tmp / "dem.tif").read_bytes())})
    two = _post(c, tmp, {"dtm": ("dem.asc", _asc_text()), "dtm_prj": ("dem.prj", PRJ)})
    zipped = _post(c, tmp, {"dtm": ("dem.zip", _zip({"avaX/dem.asc": _asc_text(), "avaX/dem.prj": PRJ}))})
    assert tif.status_code == 202, tif.text
    ref = _record(tmp, tif)
    for r in (two, zipped):
        assert r.status_code == 202, r.text
        rec = _record(tmp, r)
        for k in ("n_cells", "n_particles"):
            assert rec[k] == ref[k], (k, rec, ref)
        assert CRS.from_user_input(rec["crs"]) == CRS.from_string(R.CRS), rec


def test_asc_without_prj_gets_the_clis_error(api, tmp_path):
    from engine.errors import InputRasterError
    from engine.io import read_dtm

    c, tmp = api
    r = _post(c, tmp, {"dtm": ("dem.asc", _asc_text())})
    assert r.status_code == 422, r.text
    (tmp_path / "cli.asc").write_bytes(_asc_text())
    with pytest.raises(InputRasterError) as e:
        read_dtm(tmp_path / "cli.asc")
    body = r.json()["error"]
    assert body["field"] == "dtm" and body["message"] == e.value.message, (body, e.value.message)


def test_prj_without_an_ascii_grid_and_a_zip_without_a_grid_are_refused(api):
    c, tmp = api
    r = _post(c, tmp, {"dtm": ("dem.tif", R.write_dtm(tmp / "dem.tif").read_bytes()), "dtm_prj": ("dem.prj", PRJ)})
    assert r.status_code == 422 and r.json()["error"]["field"] == "dtm_prj", r.text
    r = _post(c, tmp, {"dtm": ("dem.zip", _zip({"readme.txt": b"no grid"}))})
    assert r.status_code == 422 and r.json()["error"]["field"] == "dtm", r.text
    assert "ESRI ASCII grid" in r.json()["error"]["message"], r.text


def test_an_asc_name_is_opened_by_the_aaigrid_driver_only(tmp_path):
    """A GeoTIFF named ``.asc`` is not guessed into a GeoTIFF: the name chooses the driver."""
    from engine.errors import InputRasterError
    from engine.io import read_dtm

    R.write_dtm(tmp_path / "dem.tif")
    (tmp_path / "fake.asc").write_bytes((tmp_path / "dem.tif").read_bytes())
    assert read_dtm(tmp_path / "dem.tif").z.shape == (R.NY, R.NX)
    with pytest.raises(InputRasterError) as e:
        read_dtm(tmp_path / "fake.asc")
    assert e.value.field == "terrain.dtm" and "not a readable raster" in e.value.message


TOML = """
[scenario]
name = "t"
end_time = 3.0
output_interval = 0.5
dimension = 2
[terrain]
dtm = "../data/dem.asc"
[release]
raster = "rel.tif"
solid_fraction = 0.6
p_rel = 0.0
[material]
rho_s = 2700.0
rho_w = 1000.0
[model.rheology]
law = "voellmy"
mu = 0.2
xi = 500.0
[model.pore_pressure]
model = "none"
[numerics]
fidelity = "screening"
particles = 200
"""


def test_the_clis_toml_is_accepted_with_its_files_matched_by_name(api):
    c, tmp = api
    asc = {"dtm": ("dem.zip", _zip({"dem.asc": _asc_text(), "dem.prj": PRJ}))}
    as_json = _post(c, tmp, asc)
    as_toml = _post(c, tmp, asc, TOML)
    assert as_toml.status_code in (200, 202), as_toml.text
    assert as_toml.json()["id"] == as_json.json()["id"]  # the same scenario, the same job
    r = _post(c, tmp, asc, TOML.replace("dem.asc", "other.asc"))
    assert r.status_code == 422 and r.json()["error"]["field"] == "terrain.dtm", r.text
    assert "other.asc" in r.json()["error"]["message"] and "'dtm'" in r.json()["error"]["message"], r.text
    r = _post(c, tmp, asc, TOML.replace('[numerics]', '[zones]\nwalls = "walls.shp"\n[numerics]'))
    assert r.status_code == 422 and r.json()["error"]["field"] == "zones.walls", r.text
    r = _post(c, tmp, asc, "[scenario\nname=1")
    assert r.status_code == 422 and r.json()["error"]["field"] == "scenario" and "TOML" in r.json()["error"]["message"], r.text


LINE = json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, "geometry": {
    "type": "LineString", "coordinates": [[R.X0 + 5.0, R.Y0 - 30.0], [R.X0 + 110.0, R.Y0 - 30.0]]}}]}).encode()


def test_report_path_is_an_upload_never_a_server_file(api):
    """report.path names a file like the other input keys: in JSON it is refused (it was read
    wherever it pointed), in TOML it is matched to the part ``path``."""
    c, tmp = api
    dtm = {"dtm": ("dem.tif", R.write_dtm(tmp / "dem.tif").read_bytes())}
    r = _post(c, tmp, dtm, json.dumps({**R.SCENARIO, "report": {"path": "/etc/hostname"}}))
    assert r.status_code == 422 and r.json()["error"]["field"] == "report.path", r.text
    toml = TOML.replace("dem.asc", "dem.tif") + '[report]\npath = "line.geojson"\n'
    r = _post(c, tmp, {**dtm, "path": ("line.geojson", LINE)}, toml)
    assert r.status_code == 202, r.text
    r = _post(c, tmp, dtm, toml)
    assert r.status_code == 422 and r.json()["error"]["field"] == "report.path", r.text
    assert "'path'" in r.json()["error"]["message"], r.text


def test_report_zones_is_an_upload_never_a_server_file(api):
    """report.zones (a zone-id raster) is an input key like the others: a path in JSON is
    refused naming it, in TOML it is matched to the part ``zones``, and without that upload the
    TOML is refused naming report.zones and the part."""
    c, tmp = api
    dtm = {"dtm": ("dem.tif", R.write_dtm(tmp / "dem.tif").read_bytes())}
    r = _post(c, tmp, dtm, json.dumps({**R.SCENARIO, "report": {"zones": "/etc/hostname"}}))
    assert r.status_code == 422 and r.json()["error"]["field"] == "report.zones", r.text
    zones = R.write_release(tmp / "z.tif", thickness=2.0).read_bytes()  # zone 2: a 10 m square, 0 around it
    toml = TOML.replace("dem.asc", "dem.tif") + '[report]\nzones = "z.tif"\n'
    r = _post(c, tmp, {**dtm, "zones": ("z.tif", zones)}, toml)
    assert r.status_code == 202, r.text
    r = _post(c, tmp, dtm, toml)
    assert r.status_code == 422 and r.json()["error"]["field"] == "report.zones", r.text
    assert "'zones'" in r.json()["error"]["message"], r.text
