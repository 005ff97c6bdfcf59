"""The sorter on the bus: minimal move plans on `sonrt/<cell>/sorter/plan` (a queryable, JSON).

Stateless, so shared: one sorter (or each member of a pool, `SONRT_FLEET_POOL_*`) serves every cell of
the fleet file its share gives it, each with the slot positions of that cell's own shelf.
"""

from __future__ import annotations

from schemas import endpoints
from schemas.sorter import PlanReply, PlanRequest
from services.sorter.geometry import default_slot_positions
from services.sorter.planner import plan
from sonrt.bus import ServiceError
from sonrt.fleet import load_fleet
from sonrt.shared import serve_stats, served_configs


def planner_for(slot_positions):
    def answer(request: PlanRequest) -> PlanReply:
        try:
            return plan(request, slot_positions)
        except ValueError as exc:  # e.g. a shelf of another size sent without slot_positions
            raise ServiceError("invalid_request", str(exc)) from exc

    return answer


def setup(node) -> None:
    fleet = load_fleet(cell=node.keys.cell)
    configs = served_configs(fleet)  # each cell's shelf, read once at start
    handlers = {cell: planner_for(default_slot_positions(config)) for cell, config in configs.items()}
    node.serve_shared(endpoints.sorter_plan, handlers, fleet.ids)
    node.cells = tuple(configs)
    serve_stats(node)
