"""The REST API (FastAPI): start a sort or a calibration, follow it, cancel it, read the shelf, the
camera calibration in force and the cell's health.

Every error answer is `{"error": "<what is wrong>"}`: 400 for a body that is not JSON, 422 for a
target the cell cannot reach, 404 for an unknown job, 409 while another job is active, 503 when the
sorter cannot be asked. OpenAPI docs are at /docs. `GET /jobs/{id}/recording` serves the recorder's
.rrd file of a job.
"""

from __future__ import annotations

import itertools
from typing import Callable, Iterator

from fastapi import FastAPI, Header, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from sse_starlette import EventSourceResponse, ServerSentEvent

from schemas.calibration import CalibrateRequest, CalibrationStatus
from schemas.executive import ApiError, Health, JobAccepted, JobEvent, JobList, JobRecord, ShelfView, SortRequest
from services.executive.runner import AlreadyFinished, Busy, InvalidTarget, JobRunner, NotFound, NotResumable, Unavailable
from sonrt.recordings import in_progress, recording_path

# What the runner raises, as the status it answers with.
_STATUS = {InvalidTarget: 422, Busy: 409, Unavailable: 503}
KEEPALIVE_S = 15  # a comment line on an idle event stream, so proxies keep it open

_ERRORS = {
    400: {"model": ApiError, "description": "the body is not valid JSON"},
    404: {"model": ApiError, "description": "no job with this id"},
    409: {"model": ApiError, "description": "another job is active, or the job already ended"},
    422: {"model": ApiError, "description": "wrong length, unknown class, or a target the sorter calls infeasible"},
    503: {"model": ApiError, "description": "the sorter cannot be reached to check the target"},
}


def _error(status: int, message: str, retry_after_s: int | None = None) -> JSONResponse:
    headers = {"Retry-After": str(retry_after_s)} if retry_after_s is not None else None
    return JSONResponse(status_code=status, content=ApiError(error=message).model_dump(), headers=headers)


def _describe(exc: RequestValidationError) -> tuple[int, str]:
    problems, status = [], 422
    for err in exc.errors():
        if err.get("type") == "json_invalid":
            status = 400
        where = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "body"
        problems.append(f"{where}: {err.get('msg')}")
    return status, "; ".join(problems)


def _sse(event: JobEvent) -> ServerSentEvent:
    return ServerSentEvent(data=event.model_dump_json(), event=event.kind, id=str(event.seq))


def create_app(runner: JobRunner) -> FastAPI:
    app = FastAPI(
        title="sonrt executive",
        description="Sorts the shelf: scan, plan, pick and place with verification; jobs, events and the cell's health.",
        version="0.1.0",
    )

    @app.exception_handler(RequestValidationError)
    def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _error(*_describe(exc))

    def accepted(submit: Callable[[], JobRecord]):
        try:
            record = submit()
        except (InvalidTarget, Busy, Unavailable) as exc:
            return _error(_STATUS[type(exc)], str(exc))
        return JobAccepted(job_id=record.job_id, state=record.state)

    @app.post("/sort", status_code=202, response_model=JobAccepted, responses={k: _ERRORS[k] for k in (400, 409, 422, 503)})
    def sort(body: SortRequest | None = None):
        """Start a sort job; without a target the cell config's default target is used."""
        return accepted(lambda: runner.submit(body.target if body is not None else None))

    @app.post("/calibrate", status_code=202, response_model=JobAccepted, responses={k: _ERRORS[k] for k in (400, 409, 422, 503)})
    def calibrate(body: CalibrateRequest | None = None):
        """Start a calibration job: the arm looks at the calibration board from the planned views, the
        hand-eye calibration is solved and, unless `dry_run` or its views disagree, put in force."""
        body = body or CalibrateRequest()
        return accepted(lambda: runner.submit_calibration(body.views, body.dry_run))

    @app.get("/calibration", response_model=CalibrationStatus, responses={503: _ERRORS[503]})
    def calibration():
        """The camera mount in force: the stored calibration's, or cell.yaml's (and why a file is not used)."""
        try:
            return runner.calibration()
        except Unavailable as exc:
            return _error(503, str(exc))

    @app.delete("/calibration", response_model=CalibrationStatus, responses={k: _ERRORS[k] for k in (409, 503)})
    def remove_calibration():
        """Go back to cell.yaml's camera mount (the file is kept as `<name>.removed`); not while a job runs."""
        try:
            return runner.remove_calibration()
        except Busy as exc:
            return _error(409, str(exc))
        except Unavailable as exc:
            return _error(503, str(exc))

    @app.get("/jobs", response_model=JobList)
    def jobs(limit: int = Query(100, ge=1, le=1000, description="at most this many, newest first")):
        """Jobs, newest first."""
        return JobList(jobs=runner.jobs(limit))

    @app.get("/jobs/{job_id}", response_model=JobRecord, responses={404: _ERRORS[404]})
    def job(job_id: str):
        try:
            return runner.get(job_id)
        except NotFound:
            return _error(404, f"no job {job_id!r}")

    @app.get("/jobs/{job_id}/events", responses={404: _ERRORS[404], 200: {"content": {"text/event-stream": {}}}})
    def events(job_id: str, last_event_id: int | None = Header(None)):
        """Server-sent events, one per transition (`event: transition`) and per finished move
        (`event: move`), until the job ends; `Last-Event-ID` resumes after that event."""
        try:
            stream = runner.follow(job_id, after_seq=-1 if last_event_id is None else last_event_id)
            first = next(stream, None)
        except NotFound:
            return _error(404, f"no job {job_id!r}")

        def body() -> Iterator[ServerSentEvent]:
            # the runner yields None while nothing happens: sse-starlette sends its own keep-alive pings
            for event in itertools.chain([first], stream):
                if event is not None:
                    yield _sse(event)

        return EventSourceResponse(body(), ping=KEEPALIVE_S, headers={"Cache-Control": "no-cache"})

    @app.post("/jobs/{job_id}/cancel", status_code=202, response_model=JobRecord, responses={k: _ERRORS[k] for k in (404, 409)})
    def cancel(job_id: str):
        """Ask the active job to stop: the arm finishes or aborts its motion and the job ends `cancelled`."""
        try:
            return runner.cancel(job_id)
        except NotFound:
            return _error(404, f"no job {job_id!r}")
        except AlreadyFinished as exc:
            return _error(409, str(exc))

    @app.post("/jobs/{job_id}/resume", status_code=202, response_model=JobRecord, responses={k: _ERRORS[k] for k in (404, 409)})
    def resume(job_id: str):
        """Go on with a job that needs help once a person has fixed the shelf (its `help_needed` says
        what), or run an interrupted job on (the executive stopped while it was active); either way the
        job starts again from a fresh scan of the shelf."""
        try:
            return runner.resume(job_id)
        except NotFound:
            return _error(404, f"no job {job_id!r}")
        except (NotResumable, Busy) as exc:
            return _error(409, str(exc))

    @app.get(
        "/jobs/{job_id}/recording",
        responses={404: _ERRORS[404], 409: _ERRORS[409], 200: {"content": {"application/octet-stream": {}}, "description": "the .rrd file"}},
    )
    def recording(job_id: str):
        """The job's rerun recording (written by the recorder service); open it with `sonrt view`."""
        try:
            runner.get(job_id)
            path = recording_path(job_id)
        except (NotFound, ValueError):
            return _error(404, f"no job {job_id!r}")
        if not path.is_file():
            if in_progress(path).is_file():
                return _error(409, f"job {job_id}'s recording is still being written (it closes 2 s after the job's last event)", retry_after_s=2)
            return _error(404, f"job {job_id} has no recording (is the recorder running?)")
        return FileResponse(path, media_type="application/octet-stream", filename=path.name)

    @app.get("/shelf", response_model=ShelfView)
    def shelf():
        """The shelf as last perceived by a job's scan (never simulation truth)."""
        return runner.shelf()

    @app.get("/health", response_model=Health)
    def health():
        """Which services the executive depends on have their liveliness token on the bus."""
        return runner.health()

    return app
