"""The fleet API (FastAPI): every cell of the fleet file in one place.

- `GET /cells`: each cell's liveliness, state (ready, busy, needs_help, lost), current job, newest job and
  last perceived shelf; `GET /cells/{cell}` one of them.
- `POST /cells/{cell}/sort` (a SortRequest, as the cell's own `POST /sort`), `POST /sort` for several cells
  at once (`{"targets": {cell: SortRequest or null}}`), `POST /cells/{cell}/jobs/{id}/cancel`.
- `GET /jobs`: every cell's jobs, newest first; `GET /events`: server-sent events of every cell's jobs
  (`event: <kind>`, data a FleetEvent: the cell and its JobEvent).
- `GET /health`: open, for a liveness probe.
Tokens and error shape as the executive's API (sonrt.rest); a cell's refusal keeps its own status
(409 busy, 422 infeasible, 404 unknown job); 404 for a cell not in the fleet, 503 for a lost one.
"""

from __future__ import annotations

from collections.abc import Iterator

from fastapi import FastAPI, Path, Query
from fastapi.responses import JSONResponse
from sse_starlette import EventSourceResponse, ServerSentEvent

from schemas.executive import JobAccepted, JobRecord, SortRequest
from schemas.fleet import (
    CELL_ID_PATTERN,
    CellJobAccepted,
    CellList,
    CellView,
    FleetJobList,
    FleetSortReply,
    FleetSortRequest,
)
from services.fleet.link import CellRefused, FleetLink
from sonrt.credentials import ApiTokens
from sonrt.rest import error, guard, responses

KEEPALIVE_S = 15
CellId = Path(pattern=CELL_ID_PATTERN, description="a cell id of the fleet file")
JobId = Path(pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
_CELL = {
    "s404": "no such cell in the fleet, or no such job",
    "s503": "the cell is lost, or its executive did not answer",
}


def create_app(link: FleetLink, tokens: ApiTokens) -> FastAPI:
    app = FastAPI(
        title="sonrt fleet",
        description="Every cell of the fleet: state, jobs, events; sort one cell or several.",
        version="0.1.0",
    )
    reads, changes = guard(app, tokens)

    def refused(exc: CellRefused) -> JSONResponse:
        return error(exc.status, str(exc))

    @app.get("/cells", response_model=CellList, dependencies=reads, responses=responses(401))
    def cells():
        """Every cell of the fleet file, in its order."""
        return CellList(cells=link.cells())

    @app.get("/cells/{cell}", response_model=CellView, dependencies=reads, responses=responses(401, 404, **_CELL))
    def cell(cell: str = CellId):
        if not link.state.knows(cell):
            return error(404, f"no cell {cell!r} in this fleet")
        return link.state.view(cell)

    @app.post(
        "/cells/{cell}/sort",
        status_code=202,
        response_model=JobAccepted,
        dependencies=changes,
        responses=responses(400, 401, 403, 404, 409, 413, 422, 503, **_CELL),
    )
    def sort_cell(body: SortRequest | None = None, cell: str = CellId):
        """Start a sort job on one cell; without a target, that cell's default target."""
        try:
            return link.sort(cell, body or SortRequest())
        except CellRefused as exc:
            return refused(exc)

    @app.post(
        "/sort",
        status_code=202,
        response_model=FleetSortReply,
        dependencies=changes,
        responses={
            **responses(400, 401, 403, 413, 422),
            207: {"model": FleetSortReply, "description": "some cells refused: each says why"},
        },
    )
    def sort(body: FleetSortRequest):
        """Start a sort job on each cell named (all at once); 202 when every cell took its job, 207 with
        each cell's answer otherwise."""
        answers = link.sort_many({cell: request or SortRequest() for cell, request in body.targets.items()})
        accepted = [
            CellJobAccepted(cell=cell, job_id=a.job_id, state=a.state, status=202)
            if isinstance(a, JobAccepted)
            else CellJobAccepted(cell=cell, error=str(a), status=a.status)
            for cell, a in answers.items()
        ]
        reply = FleetSortReply(accepted=accepted)
        if all(a.status == 202 for a in accepted):
            return reply
        return JSONResponse(status_code=207, content=reply.model_dump(mode="json"))

    @app.post(
        "/cells/{cell}/jobs/{job_id}/cancel",
        status_code=202,
        response_model=JobRecord,
        dependencies=changes,
        responses=responses(401, 403, 404, 409, 503, **_CELL),
    )
    def cancel(cell: str = CellId, job_id: str = JobId):
        try:
            return link.cancel(cell, job_id)
        except CellRefused as exc:
            return refused(exc)

    @app.get("/jobs", response_model=FleetJobList, dependencies=reads, responses=responses(401))
    def jobs(limit: int = Query(100, ge=1, le=1000, description="at most this many, newest first, across the cells")):
        found, unanswered = link.jobs(limit)
        return FleetJobList(jobs=found, unanswered=unanswered)

    @app.get("/events", dependencies=reads, responses={**responses(401), 200: {"content": {"text/event-stream": {}}}})
    def events():
        """Every cell's job events from now on (`event: <kind>`, data `{"cell": ..., "event": JobEvent}`)."""
        stream = link.hub.follow(KEEPALIVE_S)

        def body() -> Iterator[ServerSentEvent]:
            for event in stream:  # None: nothing new within the keep-alive period (sse-starlette pings)
                if event is not None:
                    yield ServerSentEvent(data=event.model_dump_json(), event=event.event.kind)

        return EventSourceResponse(body(), ping=KEEPALIVE_S, headers={"Cache-Control": "no-cache"})

    @app.get("/health")  # open: a liveness probe needs no credential
    def health():
        views = link.cells()
        return {"ok": True, "cells": len(views), "lost": [v.cell for v in views if v.state == "lost"]}

    return app
