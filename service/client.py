"""``runout calibrate --service URL``: the same calibration run by the service's workers.

Submits the scenario's input files as a base job (``POST /v1/jobs``: a Shapefile goes zipped with
its sidecar files), then ``POST /v1/calibrations`` with the ranges, follows
``GET /v1/calibrations/{id}`` and downloads the products into the output folder. Standard
library only (urllib); the API key comes from ``RUNOUT_API_KEY``. A 4xx answer becomes a
``RunoutError`` naming the field the service named.
"""

from __future__ import annotations

import io
import json
import os
import time
import urllib.error
import urllib.request
import uuid
import zipfile
from pathlib import Path
from typing import Any

from engine.errors import RunoutError

# scenario key -> multipart part of POST /v1/jobs (service/submit.py PARTS)
PART_OF = {("terrain", "dtm"): "dtm", ("release", "raster"): "release", ("release", "polygon"): "release",
           ("zones", "permeable"): "permeable", ("zones", "erodible_depth"): "erodible",
           ("observed", "polygon"): "observed", ("observed", "depth"): "observed",
           ("observed", "thalweg"): "thalweg", ("report", "zones"): "zones"}
NOT_OVER_HTTP = [("zones", "walls"), ("zones", "obstacles")]
SHAPEFILE_SIDECARS = (".shp", ".shx", ".dbf", ".prj", ".cpg", ".qpj")


class Remote:
    def __init__(self, url: str, key: str | None, timeout: float = 60.0):
        if not key:
            raise RunoutError("set RUNOUT_API_KEY to the office's API key", field="--service")
        self.url = url.rstrip("/")
        self.key = key
        self.timeout = timeout

    def request(self, method: str, path: str, body: bytes | None = None, ctype: str | None = None) -> Any:
        req = urllib.request.Request(self.url + path, data=body, method=method, headers={"X-API-Key": self.key})
        if ctype:
            req.add_header("Content-Type", ctype)
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                data = r.read()
                return json.loads(data) if r.headers.get_content_type() == "application/json" else data
        except urllib.error.HTTPError as e:
            try:
                err = json.loads(e.read()).get("error", {})
            except ValueError:
                err = {}
            raise RunoutError(f"the service answered {e.code}: {err.get('message', e.reason)}",
                              field=err.get("field") or "--service") from None
        except (urllib.error.URLError, OSError) as e:
            raise RunoutError(f"cannot reach the service at {self.url} ({e})", field="--service") from None

    def get(self, path: str) -> Any:
        return self.request("GET", path)

    def post_json(self, path: str, obj: Any) -> Any:
        return self.request("POST", path, json.dumps(obj).encode(), "application/json")

    def post_multipart(self, path: str, fields: dict[str, str], files: dict[str, tuple[str, bytes]]) -> Any:
        b = uuid.uuid4().hex
        out = io.BytesIO()
        for name, value in fields.items():
            out.write(f'--{b}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n'.encode())
            out.write(value.encode() + b"\r\n")
        for name, (fname, data) in files.items():
            out.write(f'--{b}\r\nContent-Disposition: form-data; name="{name}"; filename="{fname}"\r\n'
                      "Content-Type: application/octet-stream\r\n\r\n".encode())
            out.write(data + b"\r\n")
        out.write(f"--{b}--\r\n".encode())
        return self.request("POST", path, out.getvalue(), f"multipart/form-data; boundary={b}")


def _file_bytes(path: Path, field: str) -> tuple[str, bytes]:
    if not path.is_file():
        raise RunoutError(f"file not found: {path}", field=field)
    if path.suffix.lower() != ".shp":
        return path.name, path.read_bytes()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for ext in SHAPEFILE_SIDECARS:
            f = path.with_suffix(ext)
            if f.is_file():
                z.write(f, f.name)
    return path.with_suffix(".zip").name, buf.getvalue()


def split_inputs(raw: dict, base_dir: Path) -> tuple[dict, dict[str, tuple[str, bytes]]]:
    """(the scenario without file paths, the multipart files) of a scenario."""
    scn = json.loads(json.dumps(raw))
    files: dict[str, tuple[str, bytes]] = {}
    for sec, key in NOT_OVER_HTTP:
        v = (scn.get(sec) or {}).get(key)
        if isinstance(v, str) or (isinstance(v, dict) and "file" in v):
            raise RunoutError("a vector file here cannot be uploaded to the service; give boxes or lines in the "
                              "scenario, or calibrate locally", field=f"{sec}.{key}")
    for (sec, key), part in PART_OF.items():
        v = (scn.get(sec) or {}).get(key)
        p = v if isinstance(v, str) else v.get("file") if isinstance(v, dict) else None
        if p is None:
            continue
        q = Path(p) if Path(p).is_absolute() else base_dir / p
        files[part] = _file_bytes(q, f"{sec}.{key}")
        if isinstance(v, dict):
            v.pop("file")
        else:
            scn[sec].pop(key)
    return scn, files


def vary_body(varies: list) -> dict:
    return {v.key: ({"low": v.low, "high": v.high} if v.is_range else list(v.values)) for v in varies}


def calibrate_remote(url: str, raw: dict, base_dir: Path, varies: list, samples: int | None, sampling: str,
                     seed: int, score: str, out: Path, on_progress=None, poll_s: float = 1.0) -> dict:
    """Run a calibration on the service; products into ``out``; returns the final status."""
    remote = Remote(url, os.environ.get("RUNOUT_API_KEY"))
    scn, files = split_inputs(raw, base_dir)
    job = remote.post_multipart("/v1/jobs", {"scenario": json.dumps(scn)}, files)
    body = {"base_job": job["id"], "vary": vary_body(varies), "sampling": sampling, "seed": seed, "score": score}
    if samples is not None:
        body["samples"] = samples
    cal = remote.post_json("/v1/calibrations", body)
    while True:
        st = remote.get(f"/v1/calibrations/{cal['id']}")
        if on_progress:
            on_progress(st["members_done"] + st["members_failed"], st["members_failed"], len(st["members"]))
        if st["status"] in ("successful", "failed", "dismissed"):
            break
        time.sleep(poll_s)
    if st["status"] != "successful":
        raise RunoutError(f"the calibration {cal['id']} is {st['status']}: {st.get('message')}", field="--service")
    for p in st["products"]:
        (out / p["name"]).write_bytes(remote.get(p["href"]) if not p["name"].endswith(".json")
                                      else json.dumps(remote.get(p["href"]), indent=2).encode())
    return st
