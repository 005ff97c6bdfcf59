"""Every error kind of the cell in one table: the `kind` of a bus error reply (`sonrt.bus.ServiceError`,
`RequestFailed`), the HTTP status a REST API answers it with, and what it means.

The executive's refusals (services/executive/runner.py) each declare their kind (`kind: ClassVar[str]`);
its REST API answers them with the kind's status, its bus API replies with the kind, and the fleet API
turns a cell's kind back into the same status. tests/schemas/test_errors.py checks that every kind
raised anywhere is here.
"""

from __future__ import annotations

import logging
from typing import NamedTuple

log = logging.getLogger("sonrt.errors")


class ErrorKind(NamedTuple):
    status: int  # what a REST API answers with
    meaning: str


ERROR_KINDS: dict[str, ErrorKind] = {
    # the executive's refusals (its REST API and, over the bus, the fleet's)
    "invalid_target": ErrorKind(422, "a target the cell can never reach: wrong length, unknown class, infeasible"),
    "busy": ErrorKind(409, "another job (or trajectory) is active: wait, or cancel it"),
    "not_resumable": ErrorKind(409, "the job neither needs help nor was interrupted: nothing to resume"),
    "already_finished": ErrorKind(409, "the job already ended"),
    "not_found": ErrorKind(404, "no such job (or no recording of it)"),
    "unavailable": ErrorKind(503, "a service needed to answer is not reachable, or has nothing yet"),
    # any service
    "invalid_request": ErrorKind(422, "a request that does not fit its schema or the cell"),
    "in_progress": ErrorKind(409, "not ready yet (a recording still being written): ask again later"),
    "unknown_cell": ErrorKind(503, "a request for a cell the answering service's fleet does not have"),
    "internal": ErrorKind(503, "the handler failed unexpectedly (its exception in the message)"),
    # the asking side (sonrt.bus.request): no usable reply
    "timeout": ErrorKind(503, "no reply in time: the service is not running or cut off"),
    "bad_reply": ErrorKind(503, "a reply that does not fit its schema"),
    "error": ErrorKind(503, "an error reply of no known shape"),
    # the arm, perception and motion (the executive's steps; no REST client sees them directly)
    "blocked": ErrorKind(409, "the arm's path is blocked (a slot occupied): it may clear, ask again"),
    "bad_frame": ErrorKind(502, "a camera frame the perception pipeline cannot use"),
    "calibration_failed": ErrorKind(422, "the calibration views do not solve a hand-eye calibration"),
    "unreachable": ErrorKind(422, "no IK solution, or no line the arm can follow"),
    "collision": ErrorKind(422, "no collision-free motion found"),
    "arm_stopped": ErrorKind(409, "the arm's motion was stopped on request"),
    "arm_unreachable": ErrorKind(503, "the arm did not answer a step"),
    "arm_error": ErrorKind(502, "the arm failed a step"),
}

# A kind this table lacks comes from a peer newer than this build (a kind added there, not here yet):
# 502, the gateway's answer to a reply it cannot read, rather than 503, which says "try again later"
# when trying again gets the same unreadable answer. It is logged by name so the table can catch up.
UNKNOWN_KIND_STATUS = 502


def http_status(kind: str) -> int:
    """The status a REST API answers an error of `kind` with (UNKNOWN_KIND_STATUS, logged, for one not here)."""
    known = ERROR_KINDS.get(kind)
    if known is None:
        log.warning("error kind %r is not in schemas/errors.py (a newer peer?): answered %d", kind, UNKNOWN_KIND_STATUS)
        return UNKNOWN_KIND_STATUS
    return known.status
