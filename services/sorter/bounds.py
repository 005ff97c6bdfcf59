"""Feasibility, and the proven fewest moves of a sorting problem (the lower bound every plan reaches).

Model. A shelf is N slots; a slot holds an item class or None (empty). A target slot is a class,
None (must end empty) or "*" (don't care). A move takes the item of an occupied slot to an empty one.

The minimum, without "*" slots. The class-transition multigraph has the classes and EMPTY (None) as
vertices and one arc current[i] -> target[i] per slot whose content differs from its target (a slot
awaiting a class: EMPTY -> class; an item on a must-be-empty slot: class -> EMPTY). When the class
counts fit, every vertex has as many arcs in as out, so each weakly connected component is Eulerian
(no arc is a bridge). Let M = items not on a slot whose target is their class and C = components
without EMPTY ("closed"). Then with at least one empty slot the fewest moves are exactly M + C:
- no move lowers M + C by more than one. Moving item a from slot s (target b) to empty slot d
  (target t) removes arcs a->b, EMPTY->t and adds EMPTY->b, a->t (dropping any x->x). Removing arcs
  never merges components, and no closed component loses all its arcs (it has at least two). If a is
  sorted (a = b), M rises by one unless t = a, when the graph does not change at all; the new arcs
  EMPTY->a, a->t touch only a's component and EMPTY's (t was in EMPTY's), so C drops by at most one.
  If a is not sorted and t = a, M drops by one and C does not (b was already in EMPTY's component,
  via EMPTY->a->b). If t != a, M stays and the new arcs join at most a's component to EMPTY's. So
  M + C, which is 0 on the target, is a lower bound.
- some move always lowers it by one. If a component is closed, carry any of its items to any empty
  slot: without one arc it stays connected, and the new arcs join it to EMPTY's (C - 1). Otherwise
  follow an Euler circuit of EMPTY's component: EMPTY -> a -> b is a slot awaiting a and an item a
  awaiting b; putting that item there shortcuts the circuit to EMPTY -> b (M - 1, nothing cut off).
- so the moves of shortest plans are exactly those that lower M + C by one: an item put on a slot
  awaiting its class without cutting a closed component off (`ArcGraph.keeps_minimum`), or any item
  of a closed component carried to any empty slot. The number of empty slots never changes, so with
  none at all only a shelf already on target is feasible.

With "*" slots the minimum is the least M + C over the fillings of the "*" slots (each move lowers
every filling's M + C by at most one; follow an optimal filling's plan). It has a closed form: keep
on the "*" slots as many of their items as the leftover class counts allow (keeping fewer costs a
move per item and joins at most one component), and route every other "*" slot through one hub
vertex: arcs content -> HUB and HUB -> each leftover class or EMPTY still to be placed; join EMPTY to
the hub as well when some "*" slot is empty and some must end empty (free: an empty slot moves no
item). The hub only merges components, so this is a lower bound; an Euler circuit through the hub
pairs its arcs into a concrete filling with the same M and C, so it is reached.
tests/services/sorter check all of this against breadth-first search over shelf states.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from schemas.sorter import ANY

EMPTY = None
HUB = ("*",)  # the hub vertex of the "*" slots; a tuple, so no class string can equal it

Token = str | None
Shelf = tuple[Token, ...]
Dist = Sequence[Sequence[float]]


class UnionFind:
    __slots__ = ("parent",)

    def __init__(self) -> None:
        self.parent: dict = {}

    def find(self, x):
        parent = self.parent
        if x not in parent:
            parent[x] = x
            return x
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    def union(self, a, b) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[ra] = rb

    def closed(self) -> int:
        """Components that do not contain EMPTY."""
        roots = {self.find(v) for v in list(self.parent)}
        if EMPTY in self.parent:
            roots.discard(self.find(EMPTY))
        return len(roots)


def describe_counts(counts: Counter) -> str:
    return ", ".join(f"{n} x {cls!r}" for cls, n in sorted(counts.items()))


class SortGoal:
    """What stays fixed while a plan runs: the target and the multiset of items."""

    def __init__(self, current: Sequence[Token], target: Sequence[Token]):
        self.target: Shelf = tuple(target)
        self.n = len(target)
        self.star = [i for i, t in enumerate(target) if t == ANY]
        self.fixed = [i for i, t in enumerate(target) if t != ANY]
        self.have = Counter(x for x in current if x is not EMPTY)
        self.fixed_counts = Counter(t for t in target if t is not EMPTY and t != ANY)
        self.empties = self.n - sum(self.have.values())
        # what the "*" slots must take in the end: leftover items, the rest empty
        self.budget = self.have - self.fixed_counts  # Counter subtraction drops non-positive counts
        self.budget_empty = len(self.star) - sum(self.budget.values())

    def count_problem(self) -> str | None:
        missing = Counter({c: n - self.have[c] for c, n in self.fixed_counts.items() if n > self.have[c]})
        if missing:
            return f"the target needs more items than the shelf holds: missing {describe_counts(missing)}"
        if self.budget_empty < 0:
            extra = self.budget
            unknown = [c for c in extra if c not in self.fixed_counts]
            what = describe_counts(extra)
            if unknown:
                what += f"; not target classes: {', '.join(map(repr, sorted(unknown)))}"
            if not self.star:
                return f"the shelf holds items the target has no slot for: {what}"
            return f"{sum(extra.values())} items ({what}) must go to '*' slots, and the target has {len(self.star)}"
        return None

    def min_moves(self, state: Sequence[Token]) -> int:
        """M + C: the fewest moves from `state` (assuming the counts fit and an empty slot exists)."""
        uf = UnionFind()
        m = 0
        target = self.target
        for i in self.fixed:
            c, t = state[i], target[i]
            if c != t:
                uf.union(c, t)
                if c is not EMPTY:
                    m += 1
        if self.star:
            on_star = Counter(state[i] for i in self.star)
            hub = False
            for cls in set(on_star) | set(self.budget):
                if cls is EMPTY:
                    continue
                s, b = on_star[cls], self.budget[cls]
                if s > b:
                    m += s - b  # surplus on "*" slots: they leave
                if s != b:
                    uf.union(cls, HUB)
                    hub = True
            s, b = on_star[EMPTY], self.budget_empty
            if s != b or (hub and s >= 1 and b >= 1):
                uf.union(EMPTY, HUB)
        return m + uf.closed()


def infeasibility(current: Sequence[Token], target: Sequence[Token]) -> str | None:
    """Why no sequence of moves turns `current` into `target`; None when one does."""
    if len(current) != len(target):
        return f"current has {len(current)} slots, target {len(target)}"
    goal = SortGoal(current, target)
    problem = goal.count_problem()
    if problem:
        return problem
    if goal.empties == 0 and goal.min_moves(current) > 0:
        return "no empty slot: no item can move, and the shelf is not in the target arrangement"
    return None


def lower_bound(current: Sequence[Token], target: Sequence[Token]) -> int | None:
    """The fewest moves that reach `target`, or None if none do."""
    if infeasibility(current, target):
        return None
    return SortGoal(current, target).min_moves(current)
