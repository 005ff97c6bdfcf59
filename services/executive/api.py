"""The REST API (FastAPI): start a sort or a calibration, follow it, cancel it, read the shelf, the
camera calibration in force and the cell's health.

Every request but `GET /health` needs a bearer token (sonrt.credentials): the operator's for what
changes the cell (POST, DELETE), the operator's or the viewer's for reading. Every error answer is
`{"error": "<what is wrong>"}`: 400 for a body that is not JSON, 401 without a valid token (with
`WWW-Authenticate`), 403 for a viewer asking to change something, 413 for a body over
MAX_BODY_BYTES, 422 for a target the cell cannot reach, 404 for an unknown job, 409 while another job
is active, 503 when the sorter cannot be asked (the runner's refusals, in any route, are answered by one
handler with their kind's status: schemas/errors.py). OpenAPI docs are at /docs. `GET /jobs/{id}/recording`
serves a job's .rrd recording, which the recorder hands over the bus.

The operator console (console/: plain HTML, CSS and JavaScript) is served at `/` and `/console/`
without a token, as a browser navigates; its script sends the token a person types in with every call.
`GET /shelf/frames/{row}` is the latest camera image of a row with perception's detections drawn on it.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Callable, Iterator
from pathlib import Path as FilePath
from typing import Protocol

from fastapi import FastAPI, Header, Path, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from sse_starlette import EventSourceResponse, ServerSentEvent

from schemas.calibration import CalibrateRequest, CalibrationStatus
from schemas.config import CellConfig
from schemas.errors import http_status
from schemas.executive import (
    ApiError,
    CellLayout,
    Health,
    JobAccepted,
    JobEvent,
    JobList,
    JobRecord,
    ShelfView,
    SortRequest,
)
from services.executive.cell import DependencyLost
from services.executive.recordings import RecordingMissing
from services.executive.runner import JobRunner, Refusal
from sonrt import rest
from sonrt.bus import RequestFailed
from sonrt.credentials import ApiTokens

log = logging.getLogger("sonrt.executive.api")


class RecordingSource(Protocol):
    def open(self, job_id: str) -> tuple[int, Iterator[bytes]]:
        """(size, bytes in chunks) of a job's recording; raises RecordingMissing."""


KEEPALIVE_S = 15  # a comment line on an idle event stream, so proxies keep it open
MAX_BODY_BYTES = rest.MAX_BODY_BYTES
CONSOLE = FilePath(__file__).with_name("console")  # the operator console's static files (package data)

_responses = rest.responses
_error = rest.error


def _sse(event: JobEvent) -> ServerSentEvent:
    return ServerSentEvent(data=event.model_dump_json(), event=event.kind, id=str(event.seq))


def _css_colour(rgba: tuple[float, float, float, float]) -> str:
    return "#" + "".join(f"{round(255 * min(max(c, 0.0), 1.0)):02x}" for c in rgba[:3])


def _narrow_to_the_cell(schema: dict, config: CellConfig) -> dict:
    """The OpenAPI document's SortRequest as this cell takes it: the cell's target rules in place of the
    model's bounds for any cell (which the request is still checked against first)."""
    target = schema["components"]["schemas"]["SortRequest"]["properties"]["target"]
    for option in target["anyOf"]:
        if option.get("type") == "array":
            option.update(config.target_rules.json_schema())
    return schema


def create_app(
    runner: JobRunner,
    tokens: ApiTokens,
    max_body_bytes: int = MAX_BODY_BYTES,
    recordings: RecordingSource | None = None,
) -> FastAPI:
    """`recordings`: where job recordings come from (`recordings.BusRecordings`: the recorder over the bus)."""
    app = FastAPI(
        title="sonrt executive",
        description="Sorts the shelf: scan, plan, pick and place with verification; jobs, events and the cell's health.",
        version="0.1.0",
    )
    reads, changes = rest.guard(app, tokens, max_body_bytes)

    def openapi() -> dict:
        if app.openapi_schema is None:
            from fastapi.openapi.utils import get_openapi

            schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
            app.openapi_schema = _narrow_to_the_cell(schema, runner.config)
        return app.openapi_schema

    app.openapi = openapi

    @app.exception_handler(Refusal)
    def refused(request: Request, exc: Refusal) -> JSONResponse:
        """Whatever the runner refuses, in any route: its kind's status (schemas/errors.py), its message."""
        return _error(http_status(exc.kind), exc.message)

    def accepted(submit: Callable[[], JobRecord]) -> JobAccepted:
        record = submit()
        return JobAccepted(job_id=record.job_id, state=record.state)

    @app.post(
        "/sort",
        status_code=202,
        response_model=JobAccepted,
        dependencies=changes,
        responses=_responses(400, 401, 403, 409, 413, 422, 503),
    )
    def sort(body: SortRequest | None = None):
        """Start a sort job; without a target the cell config's default target is used."""
        return accepted(lambda: runner.submit(body.target if body is not None else None))

    @app.post(
        "/calibrate",
        status_code=202,
        response_model=JobAccepted,
        dependencies=changes,
        responses=_responses(400, 401, 403, 409, 413, 422, 503),
    )
    def calibrate(body: CalibrateRequest | None = None):
        """Start a calibration job: the arm looks at the calibration board from the planned views, the
        hand-eye calibration is solved and, unless `dry_run` or its views disagree, put in force."""
        body = body or CalibrateRequest()
        return accepted(lambda: runner.submit_calibration(body.views, body.dry_run))

    @app.get("/calibration", response_model=CalibrationStatus, dependencies=reads, responses=_responses(401, 503))
    def calibration():
        """The camera mount in force: the stored calibration's, or cell.yaml's (and why a file is not used)."""
        return runner.calibration()

    @app.delete(
        "/calibration", response_model=CalibrationStatus, dependencies=changes, responses=_responses(401, 403, 409, 503)
    )
    def remove_calibration():
        """Go back to cell.yaml's camera mount (the file is kept as `<name>.removed`); not while a job runs."""
        return runner.remove_calibration()

    @app.get("/jobs", response_model=JobList, dependencies=reads, responses=_responses(401))
    def jobs(limit: int = Query(100, ge=1, le=1000, description="at most this many, newest first")):
        """Jobs, newest first."""
        return JobList(jobs=runner.jobs(limit))

    @app.get("/jobs/{job_id}", response_model=JobRecord, dependencies=reads, responses=_responses(401, 404))
    def job(job_id: str):
        return runner.get(job_id)

    @app.get(
        "/jobs/{job_id}/events",
        dependencies=reads,
        responses={**_responses(401, 404), 200: {"content": {"text/event-stream": {}}}},
    )
    def events(
        job_id: str,
        last_event_id: str = Header(
            "", pattern=r"^([0-9]{1,18})?$", description="the seq of the last event received (empty: from the first)"
        ),
    ):
        """Server-sent events, one per transition (`event: transition`) and per finished move
        (`event: move`), until the job ends; `Last-Event-ID` resumes after that event."""
        stream = runner.follow(job_id, after_seq=int(last_event_id) if last_event_id else -1)
        first = next(stream, None)  # an unknown job is refused (404) here, before the stream starts

        def body() -> Iterator[ServerSentEvent]:
            # the runner yields None while nothing happens: sse-starlette sends its own keep-alive pings
            for event in itertools.chain([first], stream):
                if event is not None:
                    yield _sse(event)

        return EventSourceResponse(body(), ping=KEEPALIVE_S, headers={"Cache-Control": "no-cache"})

    @app.post(
        "/jobs/{job_id}/cancel",
        status_code=202,
        response_model=JobRecord,
        dependencies=changes,
        responses=_responses(401, 403, 404, 409),
    )
    def cancel(job_id: str):
        """Ask the active job to stop: the arm finishes or aborts its motion and the job ends `cancelled`."""
        return runner.cancel(job_id)

    @app.post(
        "/jobs/{job_id}/resume",
        status_code=202,
        response_model=JobRecord,
        dependencies=changes,
        responses=_responses(401, 403, 404, 409),
    )
    def resume(job_id: str):
        """Go on with a job that needs help once a person has fixed the shelf (its `help_needed` says
        what), or run an interrupted job on (the executive stopped while it was active); either way the
        job starts again from a fresh scan of the shelf."""
        return runner.resume(job_id)

    @app.get(
        "/jobs/{job_id}/recording",
        dependencies=reads,
        responses={
            **_responses(
                401,
                404,
                409,
                503,
                s404="no such job, or it has no recording",
                s409="the recorder is still writing it (Retry-After)",
                s503="the recorder did not answer",
            ),
            200: {"content": {"application/octet-stream": {}}, "description": "the .rrd file"},
        },
    )
    def recording(job_id: str):
        """The job's rerun recording, fetched from the recorder over the bus (it may run on another host);
        open it with `sonrt view`."""
        runner.get(job_id)  # an unknown job: 404
        if recordings is None:
            return _error(503, "this executive has no way to the recorder")
        try:
            size, chunks = recordings.open(job_id)
        except RecordingMissing as exc:
            return _error(exc.status, str(exc), retry_after_s=2 if exc.status == 409 else None)
        return StreamingResponse(
            chunks,
            media_type="application/octet-stream",
            headers={"Content-Length": str(size), "Content-Disposition": f'attachment; filename="{job_id}.rrd"'},
        )

    @app.get("/shelf", response_model=ShelfView, dependencies=reads, responses=_responses(401))
    def shelf():
        """The shelf as last perceived by a job's scan (never simulation truth)."""
        return runner.shelf()

    @app.get("/cell", response_model=CellLayout, dependencies=reads, responses=_responses(401))
    def cell_layout():
        """The shelf's rows and columns, the item classes and their colours, the default target and whether
        the cell can calibrate: what the operator console draws its grid and target editor from."""
        config = runner.config
        return CellLayout(
            rows=config.shelf.rows,
            slots_per_row=config.shelf.slots_per_row,
            classes={name: _css_colour(c.rgba) for name, c in config.classes.items()},
            default_target=list(config.default_target),
            can_calibrate=config.calibration_board is not None and runner.keeper is not None,
        )

    @app.get(
        "/shelf/frames/{row}",
        dependencies=reads,
        response_class=Response,
        responses={
            200: {
                "content": {"image/jpeg": {}},
                "description": "the frame, detections drawn; X-Frame-Id and X-Sim-Time say which",
            },
            401: rest.ERRORS[401],
            404: {"model": ApiError, "description": "no such row, or no scan has seen it yet"},
            503: {"model": ApiError, "description": "perception cannot be asked"},
        },
    )
    def shelf_frame(row: int = Path(ge=0, description="shelf row, 0 = top")):
        """The latest wrist-camera image a scan took of `row`, with each class's outline and every detection
        (centre, class, confidence) drawn on it, as JPEG. No capture is taken: this never moves the arm."""
        rows = runner.config.shelf.rows
        if row >= rows:
            log.info("REST: GET /shelf/frames/%d refused (404): the shelf has rows 0..%d", row, rows - 1)
            return _error(404, f"no row {row}: the shelf has rows 0..{rows - 1}")
        started = time.perf_counter()
        try:
            frame = runner.cell.row_frame(row)
        except (DependencyLost, RequestFailed) as exc:
            log.warning("REST: GET /shelf/frames/%d answered 503: perception: %s", row, exc)
            return _error(503, f"perception cannot be asked for row {row}'s frame: {exc}", retry_after_s=2)
        if not frame.seen:
            log.info("REST: GET /shelf/frames/%d answered 404: no scan has seen that row yet", row)
            return _error(404, f"no scan has seen row {row} yet")
        log.debug(
            "REST: row %d's frame %d (%d bytes) in %.1f ms",
            row,
            frame.frame_id,
            len(frame.image),
            1e3 * (time.perf_counter() - started),
        )
        headers = {
            "X-Frame-Id": str(frame.frame_id),
            "X-Sim-Time": f"{frame.sim_time:.3f}",
            "Cache-Control": "no-store",
        }
        return Response(frame.image, media_type=frame.media_type, headers=headers)

    @app.get("/", include_in_schema=False)  # open: a browser's navigation sends no token; the page asks for one
    def console():
        return FileResponse(CONSOLE / "index.html", media_type="text/html", headers={"Cache-Control": "no-cache"})

    app.mount("/console", StaticFiles(directory=CONSOLE), name="console")

    @app.get("/health", response_model=Health)  # open: a liveness probe needs no credential
    def health():
        """Which services the executive depends on have their liveliness token on the bus."""
        return runner.health()

    return app
