"""The sorter's planner: the fewest moves (proven), and among those the least arm travel.

Model. A shelf is N slots; a slot holds an item class or None (empty). A target slot is a class,
None (must end empty) or "*" (don't care). A move takes the item of an occupied slot to an empty one.

The pieces: bounds.py proves and computes the fewest moves (M + C), shortest.py finds the moves of
shortest plans, search.py the least travel among them, fill.py the best filling of "*" targets.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

from schemas.common import shelf_text
from schemas.sorter import ANY, Move, PlanReply, PlanRequest
from services.sorter import geometry
from services.sorter.bounds import EMPTY, Dist, SortGoal, Token, infeasibility, lower_bound
from services.sorter.fill import fill_stars
from services.sorter.paper import paper_sort
from services.sorter.search import exact, heuristic
from services.sorter.shortest import moves_any_target, moves_fixed_target

EXACT_MAX_SLOTS = 8  # travel is exact up to here; beyond, a heuristic keeps the move count minimal
PILOT_MAX_SLOTS = 30  # up to here the heuristic tries 3 moves per step (pilot method), beyond plain greedy
PILOTS = 3

__all__ = ["infeasibility", "lower_bound", "optimal_moves", "plan"]


def optimal_moves(
    current: Sequence[Token],
    target: Sequence[Token],
    dist: Dist,
    exact_max_slots: int = EXACT_MAX_SLOTS,
    pilots: int | None = None,
) -> list[tuple[int, int]]:
    """A shortest plan, with the least travel when N <= exact_max_slots. The instance must be feasible."""
    start, goal = tuple(current), tuple(target)
    sort_goal = SortGoal(start, goal)
    if len(start) <= exact_max_slots:
        if sort_goal.star:
            return exact(start, moves_any_target(sort_goal), dist)
        return exact(start, lambda s: moves_fixed_target(s, goal), dist)
    if sort_goal.star:
        goal = fill_stars(start, sort_goal, dist)
        assert SortGoal(start, goal).min_moves(start) == sort_goal.min_moves(start), "a filling that costs moves"
    if pilots is None:
        pilots = PILOTS if len(start) <= PILOT_MAX_SLOTS else 1
    return heuristic(start, goal, dist, pilots)


@functools.lru_cache(maxsize=16)
def _dist(positions: tuple[tuple[float, float, float], ...]) -> list[list[float]]:
    return geometry.distance_matrix(positions)


def _reached(shelf: Sequence[Token], target: Sequence[Token]) -> bool:
    return all(t == ANY or c == t for c, t in zip(shelf, target))


def plan(request: PlanRequest, default_slot_positions: Sequence[Sequence[float]] | None = None) -> PlanReply:
    """Answer one plan request. Pure: same request and positions, same reply.

    Travel is measured between `request.slot_positions`, else `default_slot_positions`, else the cell
    config's slot centers. Raises ValueError when those do not have one point per slot.
    """
    current, target = list(request.current), list(request.target)
    n = len(current)
    positions = request.slot_positions
    if positions is None:
        positions = default_slot_positions if default_slot_positions is not None else geometry.default_slot_positions()
    if len(positions) != n:
        raise ValueError(
            f"the shelf has {n} slots and the default slot positions {len(positions)}: send slot_positions"
        )
    dist = _dist(tuple(tuple(float(c) for c in p) for p in positions))
    reason = infeasibility(current, target)
    bound = None if reason else SortGoal(current, target).min_moves(current)

    if request.strategy == "paper":
        return _paper_reply(current, target, dist, bound, reason)
    if reason:
        return PlanReply(
            feasible=False, moves=[], num_moves=0, lower_bound=None, travel_m=0.0, strategy="optimal", reason=reason
        )
    pairs = optimal_moves(current, target, dist)
    moves = _as_moves(current, pairs)
    return PlanReply(
        feasible=True,
        moves=moves,
        num_moves=len(moves),
        lower_bound=bound,
        travel_m=round(geometry.travel(pairs, dist), 6),
        strategy="optimal",
        reason=None,
    )


def _as_moves(current: Sequence[Token], pairs: Sequence[tuple[int, int]]) -> list[Move]:
    shelf = list(current)
    out = []
    for src, dst in pairs:
        item = shelf[src]
        assert item is not EMPTY and shelf[dst] is EMPTY, f"illegal move {src}->{dst}"
        shelf[dst], shelf[src] = item, EMPTY
        out.append(Move(item=item, src=src, dst=dst))
    return out


def _paper_reply(current, target, dist, bound, reason) -> PlanReply:
    """The paper's plan as it is. feasible is true only when it really reaches the target; otherwise
    its moves are still given (for comparison: do not execute them) and reason says what went wrong."""
    result = paper_sort(current, target)
    pairs = [(src, dst) for _, src, dst in result.moves]
    reached = result.failure is None and _reached(result.shelf, target)
    why = None
    if not reached:
        why = "paper algorithm " + (
            f"stops: {result.failure}" if result.failure else f"ends in a wrong shelf {shelf_text(result.shelf)}"
        )
        why += f" (target {shelf_text(target)})"
        if reason:
            why += f"; and the instance is infeasible: {reason}"
    return PlanReply(
        feasible=reached,
        moves=[Move(item=item, src=src, dst=dst) for item, src, dst in result.moves],
        num_moves=len(pairs),
        lower_bound=bound,
        travel_m=round(geometry.travel(pairs, dist), 6),
        strategy="paper",
        reason=why,
    )
