"""The moves that lie on some shortest plan: those that lower M + C by one (bounds.py proves it)."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

from services.sorter.bounds import EMPTY, Shelf, SortGoal, Token


class ArcGraph:
    """The class-transition multigraph of one shelf state, for a target without "*"."""

    __slots__ = ("adj", "open", "_verdicts")

    def __init__(self, arcs):
        adj: dict = {}  # undirected: vertex -> neighbor -> number of arcs between them
        for (u, v), n in arcs.items():
            near = adj.get(u)
            if near is None:
                near = adj[u] = {}
            near[v] = near.get(v, 0) + n
            near = adj.get(v)
            if near is None:
                near = adj[v] = {}
            near[u] = near.get(u, 0) + n
        self.adj = adj
        self.open = set()  # the vertices of EMPTY's component
        if EMPTY in adj:
            self.open.add(EMPTY)
            stack = [EMPTY]
            while stack:
                for w in adj[stack.pop()]:
                    if w not in self.open:
                        self.open.add(w)
                        stack.append(w)
        self._verdicts: dict[tuple, bool] = {}

    def closed(self, cls: str) -> bool:
        """Is the component of `cls` closed (no EMPTY): its items need one buffer move?"""
        return cls not in self.open

    def keeps_minimum(self, a: str, b: Token) -> bool:
        """Does putting an item of class `a` that awaits `b` on a slot awaiting `a` lower M + C by one?

        M drops by one; the arcs EMPTY->a and a->b go and EMPTY->b comes. C rises by one exactly when
        that cuts a's remaining arcs off from both EMPTY and b (b is joined to EMPTY by the new arc).
        """
        verdict = self._verdicts.get((a, b))
        if verdict is None:
            verdict = self._verdicts[(a, b)] = self._keeps(a, b)
        return verdict

    def _keeps(self, a: str, b: Token) -> bool:
        adj = self.adj
        near = adj[a]
        cut_empty = 2 if b is EMPTY else 1  # arcs a-EMPTY that go
        if near.get(EMPTY, 0) > cut_empty or (b is not EMPTY and near.get(b, 0) > 1):
            return True  # still next to EMPTY, or to b
        if sum(near.values()) == 2:
            return True  # nothing of a is left behind
        seen, stack = {a}, [a]
        while stack:
            u = stack.pop()
            for w, n in adj[u].items():
                if w in seen:
                    continue
                if u == a and n <= (cut_empty if w is EMPTY else 1 if w == b else 0):
                    continue
                if w is EMPTY or w == b:
                    return True
                seen.add(w)
                stack.append(w)
        return False


def arcs_of(state: Sequence[Token], target: Sequence[Token]):
    """(arcs, mismatched items (slot, class, target), slots awaiting each class, empty slots)."""
    arcs: dict[tuple, int] = {}
    mismatched = []
    holes: dict[str, list[int]] = {}
    empties = []
    for i, (c, t) in enumerate(zip(state, target)):
        if c is EMPTY:
            empties.append(i)
            if t is not EMPTY:
                if t in holes:
                    holes[t].append(i)
                else:
                    holes[t] = [i]
                key = (EMPTY, t)
                arcs[key] = arcs.get(key, 0) + 1
        elif c != t:
            mismatched.append((i, c, t))
            key = (c, t)
            arcs[key] = arcs.get(key, 0) + 1
    return arcs, mismatched, holes, empties


def moves_fixed_target(state: Shelf, target: Shelf) -> list[tuple[int, int]]:
    """Every (src, dst) that lowers M + C by one, for a target without "*" (feasible instance)."""
    arcs, mismatched, holes, empties = arcs_of(state, target)
    if not mismatched:
        return []
    graph = ArcGraph(arcs)
    out = []
    for i, a, b in mismatched:
        if graph.closed(a):  # carry it to any empty slot: joins its component to EMPTY's
            out.extend((i, j) for j in empties)
        elif a in holes and graph.keeps_minimum(a, b):
            out.extend((i, j) for j in holes[a])
    return out


def moves_any_target(goal: SortGoal) -> Callable[[Shelf], list[tuple[int, int]]]:
    """Every (src, dst) that lowers the minimum by one, for any target (by evaluating each move)."""

    @functools.cache
    def h(state: Shelf) -> int:
        return goal.min_moves(state)

    def moves(state: Shelf) -> list[tuple[int, int]]:
        here = h(state)
        if here == 0:
            return []
        items = [i for i, x in enumerate(state) if x is not EMPTY]
        empties = [j for j, x in enumerate(state) if x is EMPTY]
        out = []
        for i in items:
            for j in empties:
                if h(after(state, i, j)) == here - 1:
                    out.append((i, j))
        return out

    return moves


def after(state: Shelf, src: int, dst: int) -> Shelf:
    s = list(state)
    s[dst], s[src] = s[src], EMPTY
    return tuple(s)
