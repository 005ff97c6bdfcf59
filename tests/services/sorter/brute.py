"""Brute force over shelf states, independent of the planner: the ground truth of the sorter tests."""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Sequence

ANY = "*"


def orbit(items: Sequence[str], n: int) -> list[tuple]:
    """Every arrangement of `items` in `n` slots (the states any plan can visit), in a fixed order."""
    base = list(items) + [None] * (n - len(items))
    return sorted(set(itertools.permutations(base)), key=lambda s: [("" if x is None else x) for x in s])


def is_goal(state: Sequence, target: Sequence) -> bool:
    return all(t == ANY or c == t for c, t in zip(state, target))


def neighbors(state: tuple):
    for i, x in enumerate(state):
        if x is None:
            continue
        for j, y in enumerate(state):
            if y is None:
                s = list(state)
                s[j], s[i] = x, None
                yield (i, j), tuple(s)


def distances_to_goal(states: Sequence[tuple], target: Sequence) -> dict[tuple, int]:
    """Fewest moves from each state to any goal state (moves are reversible: BFS from the goals)."""
    dist = {s: 0 for s in states if is_goal(s, target)}
    queue = deque(dist)
    while queue:
        s = queue.popleft()
        for _, u in neighbors(s):
            if u not in dist:
                dist[u] = dist[s] + 1
                queue.append(u)
    return dist


def shortest_plan_moves(state: tuple, dist: dict[tuple, int]) -> set[tuple[int, int]]:
    """The moves that start some shortest plan from `state`."""
    return {move for move, u in neighbors(state) if dist.get(u) == dist[state] - 1}


def least_travel(state: tuple, dist: dict[tuple, int], d: Sequence[Sequence[float]]) -> float:
    """Least travel over every shortest plan (exhaustive, memoized on state and arm slot)."""
    memo: dict = {}

    def go(s: tuple, last) -> float:
        if dist[s] == 0:
            return 0.0
        key = (s, last)
        if key not in memo:
            best = math.inf
            for (i, j), u in neighbors(s):
                if dist.get(u) == dist[s] - 1:
                    c = d[i][j] + (d[last][i] if last is not None else 0.0) + go(u, j)
                    best = min(best, c)
            memo[key] = best
        return memo[key]

    return go(state, None)


def replay(current: Sequence, moves) -> list:
    """Execute (item, src, dst) moves, asserting each is legal; return the final shelf."""
    shelf = list(current)
    for item, src, dst in moves:
        assert shelf[src] is not None, f"move {src}->{dst}: slot {src} is empty"
        assert shelf[src] == item, f"move {src}->{dst}: slot {src} holds {shelf[src]!r}, not {item!r}"
        assert shelf[dst] is None, f"move {src}->{dst}: slot {dst} is occupied"
        shelf[dst], shelf[src] = item, None
    return shelf


def replay_pairs(current: Sequence, moves) -> list:
    """Execute (src, dst) moves, asserting each is legal; return the final shelf."""
    shelf = list(current)
    for src, dst in moves:
        assert shelf[src] is not None and shelf[dst] is None, f"illegal move {src}->{dst} on {shelf}"
        shelf[dst], shelf[src] = shelf[src], None
    return shelf


def line_positions(n: int, pitch: float = 0.15) -> list[tuple[float, float, float]]:
    """n slot centers in a row, `pitch` apart (for shelves other than the cell config's six slots)."""
    return [(0.5, k * pitch, 0.3) for k in range(n)]
