"""Least travel among the shortest plans: exact dynamic programming for small shelves, the pilot
method and greedy beyond; both only ever take moves of shortest plans, so the count stays minimal.

Travel. Among the shortest plans, the least sum over moves of the carry src->dst plus the empty
transit from the previous move's dst to this move's src (straight lines between slot centers; the
approach to the first pick is not counted). Exact for N <= 8: dynamic programming over (shelf, slot
the arm is at), along the moves above only. Beyond 8 slots a heuristic that only ever takes such
moves, so the move count stays minimal: the pilot method (try the 3 cheapest moves, finish each
greedily, keep the best) up to 30 slots, plain greedy (cheapest move next) beyond.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Callable

import numpy as np

from services.sorter.bounds import EMPTY, Dist, Shelf
from services.sorter.shortest import ArcGraph, after, arcs_of

VECTORIZE_ABOVE = 400  # compare a group of candidate moves with numpy when it has more pairs than this


def exact(start: Shelf, moves_of: Callable[[Shelf], list[tuple[int, int]]], dist: Dist) -> list[tuple[int, int]]:
    """Dynamic programming over (shelf, slot the arm is at), only along moves of shortest plans."""
    options_cache: dict[Shelf, list[tuple[int, int]]] = {}
    best: dict[tuple[Shelf, int | None], tuple[float, tuple[int, int] | None]] = {}

    def solve(state: Shelf, last: int | None) -> float:
        key = (state, last)
        hit = best.get(key)
        if hit is not None:
            return hit[0]
        options = options_cache.get(state)
        if options is None:
            options = options_cache[state] = moves_of(state)
        cost, choice = 0.0, None
        if options:
            cost = math.inf
            for src, dst in options:
                c = dist[src][dst] + solve(after(state, src, dst), dst)
                if last is not None:
                    c += dist[last][src]
                if c < cost - 1e-12:
                    cost, choice = c, (src, dst)
        best[key] = (cost, choice)
        return cost

    solve(start, None)
    plan, state, last = [], start, None
    while True:
        choice = best[(state, last)][1]
        if choice is None:
            return plan
        plan.append(choice)
        state, last = after(state, *choice), choice[1]


class Walk:
    """A shelf on its way to a target without "*", one move of a shortest plan at a time.

    Kept by arc type (class -> target class): whether a type of move keeps the minimum is decided
    once per type and step, and only for the cheapest candidates.
    """

    def __init__(self, start: Shelf, target: Shelf, dist: Dist):
        self.target, self.dist = target, dist
        self.dist_np = None  # the distances as an array, made when a large group of moves is compared
        self.state = list(start)
        arcs, mismatched, holes, empties = arcs_of(start, target)
        self.arcs = Counter(arcs)
        self.items: dict[tuple, set[int]] = defaultdict(set)  # (class, target) -> slots of such items
        for i, c, t in mismatched:
            self.items[(c, t)].add(i)
        self.holes: dict[str, set[int]] = defaultdict(set, {c: set(v) for c, v in holes.items()})
        self.empties: set[int] = set(empties)
        self.last: int | None = None
        self.cost = 0.0
        self.plan: list[tuple[int, int]] = []

    def copy(self) -> Walk:
        other = object.__new__(Walk)
        other.target, other.dist, other.dist_np = self.target, self.dist, self.dist_np
        other.state = list(self.state)
        other.arcs = Counter(self.arcs)
        other.items = defaultdict(set, {k: set(v) for k, v in self.items.items()})
        other.holes = defaultdict(set, {k: set(v) for k, v in self.holes.items()})
        other.empties = set(self.empties)
        other.last, other.cost, other.plan = self.last, self.cost, list(self.plan)
        return other

    def done(self) -> bool:
        return not self.items

    def candidates(self, k: int) -> list[tuple[float, int, int]]:
        """The k cheapest (transit + carry, src, dst) moves that keep the minimum."""
        graph = ArcGraph(self.arcs)
        found = []  # (cost, src, dst, type to check or None)
        for (a, b), srcs in self.items.items():
            if graph.closed(a):
                dsts, check = self.empties, None
            elif self.holes.get(a):
                dsts, check = self.holes[a], (a, b)
            else:
                continue
            if k == 1:
                found.append((*self._cheapest(srcs, dsts), check))
            else:
                found.extend((*move, check) for move in self._pairs(srcs, dsts))
        found.sort(key=lambda f: f[:3])
        out = []
        for cost, src, dst, check in found:
            if check is None or graph.keeps_minimum(*check):
                out.append((cost, src, dst))
                if len(out) == k:
                    break
        assert out, "no move of a shortest plan: the minimum is wrong"
        return out

    def _pairs(self, srcs, dsts):
        dist, last = self.dist, self.last
        for src in srcs:
            row = dist[src]
            approach = dist[last][src] if last is not None else 0.0
            for dst in dsts:
                yield (approach + row[dst], src, dst)

    def _cheapest(self, srcs, dsts) -> tuple[float, int, int]:
        if len(srcs) * len(dsts) <= VECTORIZE_ABOVE:
            return min(self._pairs(srcs, dsts))
        if self.dist_np is None:
            self.dist_np = np.asarray(self.dist, dtype=float)
        s = np.sort(np.fromiter(srcs, dtype=np.intp, count=len(srcs)))
        d = np.sort(np.fromiter(dsts, dtype=np.intp, count=len(dsts)))
        cost = self.dist_np[np.ix_(s, d)]
        if self.last is not None:
            cost = cost + self.dist_np[self.last, s][:, None]
        r, c = divmod(int(np.argmin(cost)), len(d))
        return (float(cost[r, c]), int(s[r]), int(d[c]))

    def apply(self, src: int, dst: int) -> None:
        a, b, t = self.state[src], self.target[src], self.target[dst]
        self.cost += self.dist[src][dst] + (self.dist[self.last][src] if self.last is not None else 0.0)
        self.items[(a, b)].discard(src)
        if not self.items[(a, b)]:
            del self.items[(a, b)]
        decrement(self.arcs, (a, b))
        self.empties.discard(dst)
        if t is not EMPTY:
            self.holes[t].discard(dst)
            decrement(self.arcs, (EMPTY, t))
        if t != a:  # a buffer move: the item still waits
            self.items[(a, t)].add(dst)
            self.arcs[(a, t)] += 1
        self.empties.add(src)
        if b is not EMPTY:
            self.holes[b].add(src)
            self.arcs[(EMPTY, b)] += 1
        self.state[dst], self.state[src] = a, EMPTY
        self.plan.append((src, dst))
        self.last = dst

    def finish_greedy(self) -> Walk:
        while self.items:
            _, src, dst = self.candidates(1)[0]
            self.apply(src, dst)
        return self


def decrement(counter: Counter, key) -> None:
    counter[key] -= 1
    if counter[key] <= 0:
        del counter[key]


def heuristic(start: Shelf, target: Shelf, dist: Dist, pilots: int) -> list[tuple[int, int]]:
    """The pilot method: at each step try the `pilots` cheapest moves, finish each greedily, keep the
    move whose finished plan is shortest in travel (pilots=1: plain greedy, cheapest move first)."""
    walk = Walk(start, target, dist)
    if pilots <= 1:
        return walk.finish_greedy().plan
    while not walk.done():
        options = walk.candidates(pilots)
        if len(options) == 1:
            walk.apply(options[0][1], options[0][2])
            continue
        best = None
        for _, src, dst in options:
            trial = walk.copy()
            trial.apply(src, dst)
            total = trial.finish_greedy().cost
            if best is None or total < best[0] - 1e-12:
                best = (total, src, dst)
        walk.apply(best[1], best[2])
    return walk.plan
