"""The executive's jobs on the bus, beside its REST API: what the fleet API (another process, perhaps
another host) asks each cell.

- `executive/status` (StatusQuery -> CellStatus): idle or busy, the active and the newest job, the last
  perceived shelf, the health of what the cell needs.
- `executive/sort` (SortRequest -> JobAccepted), `executive/jobs` (JobsQuery -> JobList),
  `executive/cancel` (JobRef -> JobRecord): as the REST routes, with the runner's refusals as error
  replies of the kind each declares (`invalid_target`, `busy`, `unavailable`, `not_found`,
  `already_finished`); schemas/errors.py says each one's REST status, which the fleet API answers with.
- `executive/calibration_in_force` (-> CalibrationChanged): the camera mount in force, for a service
  that starts after the announcement (a shared motion or recorder on another host has no calibration file).
"""

from __future__ import annotations

import time

from schemas import endpoints
from schemas.executive import JobAccepted, JobList, JobRecord, SortRequest
from schemas.fleet import CellStatus, JobRef
from services.executive.calibration_keeper import CalibrationKeeper
from services.executive.runner import JobRunner, NotFound, Refusal
from sonrt.bus import ServiceError


def cell_status(cell: str, runner: JobRunner) -> CellStatus:
    health = runner.health()
    newest = runner.jobs(1)
    active = None
    if health.active_job is not None:
        try:
            active = runner.get(health.active_job)
        except NotFound:  # ended and dropped between the two reads
            active = None
    state = "idle" if active is None else "needs_help" if active.state == "needs_help" else "busy"
    return CellStatus(
        cell=cell,
        at=time.time(),
        state=state,
        active_job=active,
        latest_job=newest[0] if newest else None,
        shelf=runner.shelf(),
        health=health,
    )


def _refusing(call):
    """The runner's refusals as error replies of their kind (schemas/errors.py)."""
    try:
        return call()
    except Refusal as exc:
        raise ServiceError(exc.kind, exc.message) from exc


def serve(node, runner: JobRunner, keeper: CalibrationKeeper | None) -> None:
    keys = node.keys

    def sort(request: SortRequest) -> JobAccepted:
        record = _refusing(lambda: runner.submit(request.target))
        return JobAccepted(job_id=record.job_id, state=record.state)

    def cancel(request: JobRef) -> JobRecord:
        return _refusing(lambda: runner.cancel(request.job_id))

    node.serve(endpoints.executive_status, lambda _: cell_status(keys.cell, runner))
    node.serve(endpoints.executive_sort, sort)
    node.serve(endpoints.executive_jobs, lambda query: JobList(jobs=runner.jobs(query.limit)))
    node.serve(endpoints.executive_cancel, cancel)
    if keeper is not None:
        node.serve(endpoints.calibration_in_force, lambda _: keeper.in_force())
