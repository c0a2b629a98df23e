"""Status codes of one checkout's API for the small hostile inputs of issue 12 (a benchmark, not a
test; compare two checkouts, e.g. one made with ``git archive <commit>``):

    python benchmarks/probe_hostile_api.py <checkout root> > result.json

The checkout's own ``create_app`` in-process (``serve --local`` settings, upload limit 5 MB,
particle limit 5000), this checkout's ``tests/service/svc_rasters.py`` in its tests folder.
Cases: scenario JSON nested 100000 deep, ``release.thickness = inf`` with a GeoJSON release,
a lognormal distribution with sigma 100, a NaN ensemble threshold, a GeoJSON release whose CRS
is the URL of a local listener (and how many requests reached it), ``output_interval = 1e-6``
with ``end_time = 3``, a cron firing every second with 200 members, 200 submissions in a row
(how many got 429).
"""

from __future__ import annotations

import http.server
import json
import resource
import sys
import tempfile
import threading
from pathlib import Path

GEOGCS = (b'GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563]],PRIMEM["Greenwich",0],'
          b'UNIT["degree",0.0174532925199433]]')


def main(root: Path) -> dict:
    sys.path.insert(0, str(root))
    sys.path.insert(0, str(root / "tests" / "service"))
    import svc_rasters as R
    from fastapi.testclient import TestClient
    from rasterio.warp import transform_geom

    from service.app import create_app
    from worker.settings import Settings

    d = Path(tempfile.mkdtemp())
    dtm, rel = R.write_dtm(d / "dtm.tif"), R.write_release(d / "r.tif")
    hits: list[str] = []

    class Listener(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802
            hits.append(self.path)
            self.send_response(200)
            self.send_header("Content-Length", str(len(GEOGCS)))
            self.end_headers()
            self.wfile.write(GEOGCS)

        def log_message(self, *a):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Listener)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    s = Settings(job_store=d / "store", api_keys="north=k", local=True, beat_tick_s=600, max_upload_mb=5,
                 max_particles=5000)
    scn = R.SCENARIO
    out: dict = {}

    def parts(release=None):
        return {"dtm": ("dtm.tif", dtm.read_bytes()), "release": release or ("r.tif", rel.read_bytes())}

    def job(files, scenario_text):
        return c.post("/v1/jobs", files=files, data={"scenario": scenario_text}).status_code

    with TestClient(create_app(s), headers={"X-API-Key": "k"}, raise_server_exceptions=False) as c:
        out["deep JSON scenario"] = job(parts(), "[" * 100000 + "]" * 100000)
        inf = json.loads(json.dumps(scn))
        inf["release"]["thickness"] = float("inf")
        gj = R.write_release_geojson(d / "g.geojson", thickness=None)
        out["release.thickness = inf"] = job(parts(("g.geojson", gj.read_bytes())), json.dumps(inf))
        base = c.post("/v1/jobs", files=parts(), data={"scenario": json.dumps(scn)}).json()["id"]
        out["lognormal sigma 100"] = c.post("/v1/ensembles", json={
            "base_job": base, "members": 2,
            "distributions": {"model.rheology.mu": {"dist": "lognormal", "mu": 0, "sigma": 100}}}).status_code
        nan_body = '{"base_job": "' + base + '", "thresholds": {"depth": [NaN]}}'
        out["NaN threshold"] = c.post("/v1/ensembles", content=nan_body.encode(),
            headers={"Content-Type": "application/json"}).status_code
        g = json.loads(gj.read_text())
        g["features"][0]["properties"]["thickness"] = 1.0
        g["features"][0]["geometry"] = transform_geom("EPSG:4326", "EPSG:32633", g["features"][0]["geometry"])
        g["crs"] = {"type": "name", "properties": {"name": f"http://127.0.0.1:{srv.server_address[1]}/crs"}}
        out["GeoJSON crs URL"] = job(parts(("u.geojson", json.dumps(g).encode())), json.dumps(scn))
        out["GeoJSON crs URL: requests reaching the listener"] = len(hits)
        frames = json.loads(json.dumps(scn))
        frames["scenario"].update(end_time=3.0, output_interval=1e-6)
        out["output_interval 1e-6"] = job(parts(), json.dumps(frames))
        out["cron every second, 200 members"] = c.post("/v1/schedules", json={
            "cron": "* * * * * *",
            "ensemble": {"base_job": base, "sweeps": {"model.rheology.xi": [float(100 + i) for i in range(200)]}}}
        ).status_code
        codes = [job(parts(), "{}") for _ in range(200)]
        out["200 submissions in a row: 429s"] = codes.count(429)
    out["probe peak RSS MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    srv.shutdown()
    return out


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]).resolve()), indent=1))
