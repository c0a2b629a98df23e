"""``/v1/jobs``: submit, status, list, results, cancel."""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Depends, File, Form, Query, Request, Response, UploadFile
from fastapi.responses import FileResponse

from service.auth import office_of
from service.errors import Conflict, NotFound
from service.ratelimit import Submitter
from service.submit import Upload, accept_job
from service.views import job_view, media_type, run_products
from worker.jobs import SUCCESSFUL, TERMINAL
from worker.store import is_id

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
Office = Annotated[str, Depends(office_of)]
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}$")


def own_job(request: Request, job_id: str, office: str) -> dict:
    """The office's job, or 404 (another office's job is not found either)."""
    store = request.app.state.ctx.store
    rec = store.read_job(job_id) if is_id(job_id) else None
    if rec is None or rec.get("office") != office:
        raise NotFound(f"no job {job_id}", field="id")
    return rec


@router.post("", status_code=202, summary="Submit a job",
             responses={200: {"description": "identical job exists (returned, not rerun)"},
                        202: {"description": "queued"}, 413: {"description": "a size limit"},
                        422: {"description": "invalid scenario or inputs"},
                        429: {"description": "RUNOUT_RATE_LIMIT reached (Retry-After)"}})
def submit_job(
    request: Request,
    response: Response,
    office: Submitter,
    dtm: Annotated[UploadFile, File(description="Terrain elevation in a projected CRS: a GeoTIFF, or an ESRI ASCII grid (.asc) with its .prj zipped with it or as the part dtm_prj.")],
    release: Annotated[UploadFile, File(description="Release thickness GeoTIFF (any grid/CRS), or polygons: GeoJSON, GeoPackage (release.layer), FlatGeobuf or a zipped Shapefile.")],
    scenario: Annotated[str, Form(description="The scenario as JSON, file paths left out, or the TOML file the CLI "
                                              "runs (each file key names an uploaded part's file name); its JSON Schema "
                                              "(every key, law and range) is served at GET /v1/scenario-schema.")],
    permeable: Annotated[UploadFile | None, File(description="Permeable zones GeoTIFF (non-zero = drains), or polygons (a vector file as for release).")] = None,
    erodible: Annotated[UploadFile | None, File(description="Erodible bed depth GeoTIFF (m), or polygons with a depth attribute (a vector file as for release).")] = None,
    observed: Annotated[UploadFile | None, File(description="Observed event: deposit or affected-area polygons (a vector file as for release) or a depth GeoTIFF; the job writes scores.json.")] = None,
    thalweg: Annotated[UploadFile | None, File(description="A line down the path (vector file) for the runout along it in scores.json.")] = None,
    path: Annotated[UploadFile | None, File(description="A line down the path (vector file), report.path: the runout along it in summary.json, profile.csv and profile.png.")] = None,
    zones: Annotated[UploadFile | None, File(description="Zone ids GeoTIFF (whole numbers; 0 or nodata outside every zone), report.zones: deposited and release volume, peak speed and area reached per zone in summary.json.")] = None,
    dtm_prj: Annotated[UploadFile | None, File(description="The .prj of an ESRI ASCII grid uploaded as dtm.")] = None,
    release_prj: Annotated[UploadFile | None, File(description="The .prj of an ESRI ASCII grid uploaded as release.")] = None,
    permeable_prj: Annotated[UploadFile | None, File(description="The .prj of an ESRI ASCII grid uploaded as permeable.")] = None,
    erodible_prj: Annotated[UploadFile | None, File(description="The .prj of an ESRI ASCII grid uploaded as erodible.")] = None,
    observed_prj: Annotated[UploadFile | None, File(description="The .prj of an ESRI ASCII grid uploaded as observed.")] = None,
    zones_prj: Annotated[UploadFile | None, File(description="The .prj of an ESRI ASCII grid uploaded as zones.")] = None,
    rerun: Annotated[bool, Query(description="Run again even if an identical job finished.")] = False,
) -> dict:
    ctx = request.app.state.ctx
    uploads = [Upload(name, f.filename, f.file) for name, f in
               (("dtm", dtm), ("release", release), ("permeable", permeable), ("erodible", erodible),
                ("observed", observed), ("thalweg", thalweg), ("path", path), ("zones", zones), ("dtm_prj", dtm_prj), ("release_prj", release_prj),
                ("permeable_prj", permeable_prj), ("erodible_prj", erodible_prj), ("observed_prj", observed_prj), ("zones_prj", zones_prj))
               if f is not None]
    rec, queued = accept_job(ctx.settings, ctx.store, ctx.dispatcher, office, uploads, scenario, rerun=rerun)
    response.status_code = 202 if queued else 200
    response.headers["Location"] = f"/v1/jobs/{rec['id']}"
    view = job_view(rec)
    view["status_url"] = f"/v1/jobs/{rec['id']}"
    return view


@router.get("", summary="List the office's jobs")
def list_jobs(
    request: Request,
    office: Office,
    limit: Annotated[int, Query(ge=1, le=1000)] = 50,
    offset: Annotated[int, Query(ge=0)] = 0,
    status: Annotated[str | None, Query(pattern="^(accepted|running|successful|failed|dismissed)$")] = None,
    include_members: Annotated[bool, Query(description="Also list ensemble members.")] = False,
) -> dict:
    recs = request.app.state.ctx.store.list_jobs(office)
    if not include_members:
        recs = [r for r in recs if not r.get("ensemble")]
    if status:
        recs = [r for r in recs if r["status"] == status]
    page = recs[offset:offset + limit]
    links = [{"href": f"/v1/jobs?limit={limit}&offset={offset}", "rel": "self"}]
    if offset + limit < len(recs):
        links.append({"href": f"/v1/jobs?limit={limit}&offset={offset + limit}", "rel": "next"})
    if offset > 0:
        links.append({"href": f"/v1/jobs?limit={limit}&offset={max(0, offset - limit)}", "rel": "prev"})
    return {"jobs": [job_view(r) for r in page], "total": len(recs), "limit": limit, "offset": offset,
            "links": links}


@router.get("/{job_id}", summary="Status of a job")
def get_job(request: Request, job_id: str, office: Office) -> dict:
    return job_view(own_job(request, job_id, office))


@router.delete("/{job_id}", summary="Cancel a job (state dismissed)")
def cancel_job(request: Request, job_id: str, office: Office) -> dict:
    from worker.execute import dismiss_job

    ctx = request.app.state.ctx
    rec = own_job(request, job_id, office)
    if rec["status"] in TERMINAL:
        return job_view(rec)
    rec = dismiss_job(ctx.store, job_id)
    if rec["status"] == "dismissed" and rec.get("task_id") and not rec.get("ensemble"):
        try:
            ctx.dispatcher.revoke(rec["task_id"])
        except Exception:  # the state is what counts: the worker checks it
            pass
    return job_view(rec)


def _outputs(request: Request, rec: dict):
    if rec["status"] != SUCCESSFUL:
        raise Conflict(f"the job is {rec['status']}; results exist once it is successful", field="status",
                       type_="result_not_ready")
    return request.app.state.ctx.store.job_dir(rec["id"]) / "outputs"


@router.get("/{job_id}/results", summary="Products of a successful job")
def list_results(request: Request, job_id: str, office: Office) -> dict:
    rec = own_job(request, job_id, office)
    out = _outputs(request, rec)
    names = sorted(p.name for p in out.iterdir() if p.is_file() and not p.name.startswith("."))
    order = {n: i for i, n in enumerate(run_products())}
    names.sort(key=lambda n: (order.get(n, len(order)), n))
    return {"id": job_id, "products": [
        {"name": n, "href": f"/v1/jobs/{job_id}/results/{n}", "type": media_type(n, cog=True), "bytes": (out / n).stat().st_size}
        for n in names]}


@router.get("/{job_id}/results/{name}", summary="Download one product", response_class=FileResponse)
def get_result(request: Request, job_id: str, name: str, office: Office) -> FileResponse:
    rec = own_job(request, job_id, office)
    out = _outputs(request, rec)
    if not _NAME.match(name) or not (out / name).is_file():
        have = [p["name"] for p in list_results(request, job_id, office)["products"]]
        raise NotFound(f"no product {name}; this job has: {', '.join(have)}", field="name")
    return FileResponse(out / name, media_type=media_type(name, cog=True), filename=name)
