"""The sorter on the bus: minimal move plans on `sonrt/<cell>/sorter/plan` (a queryable, JSON)."""

from __future__ import annotations

from schemas.sorter import PlanReply, PlanRequest
from services.sorter.geometry import default_slot_positions
from services.sorter.planner import plan
from sonrt.bus import ServiceError


def setup(node) -> None:
    slot_positions = default_slot_positions()  # the cell config's shelf, read once at start

    def answer(request: PlanRequest) -> PlanReply:
        try:
            return plan(request, slot_positions)
        except ValueError as exc:  # e.g. a shelf of another size sent without slot_positions
            raise ServiceError("invalid_request", str(exc)) from exc

    node.queryable(node.keys.sorter_plan, PlanRequest, answer)
