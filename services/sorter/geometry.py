"""Slot centers and the arm-travel measure the planner minimizes."""

from __future__ import annotations

import math
from collections.abc import Sequence

from schemas.common import Vec3
from schemas.config import CellConfig


def default_slot_positions(config: CellConfig | None = None) -> list[Vec3]:
    """The slot centers of the cell config's shelf (the config file the other services read)."""
    if config is None:
        from sonrt.config import load_cell_config

        config = load_cell_config()
    shelf = config.shelf
    return [shelf.slot_floor(k) for k in range(shelf.num_slots)]


def distance_matrix(positions: Sequence[Sequence[float]]) -> list[list[float]]:
    """Straight-line distance between every pair of slot centers [m]."""
    pts = [tuple(float(c) for c in p) for p in positions]
    return [[math.dist(p, q) for q in pts] for p in pts]


def travel(moves: Sequence[tuple[int, int]], dist: Sequence[Sequence[float]]) -> float:
    """Carry src->dst of every move plus the empty transit from the previous move's dst to its src.

    The approach to the first pick is not counted: where the arm starts is not the planner's business.
    """
    total = 0.0
    last = None
    for src, dst in moves:
        if last is not None:
            total += dist[last][src]
        total += dist[src][dst]
        last = dst
    return total
