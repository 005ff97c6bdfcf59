"""The sorter's planner: the fewest moves (proven), and among those the least arm travel.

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
  awaiting its class without cutting a closed component off (`_ArcGraph.keeps_minimum`), or any item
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

Travel. Among the shortest plans, the least sum over moves of the carry src->dst plus the empty
transit from the previous move's dst to this move's src (straight lines between slot centers; the
approach to the first pick is not counted). Exact for N <= 8: dynamic programming over (shelf, slot
the arm is at), along the moves above only. Beyond 8 slots a heuristic that only ever takes such
moves, so the move count stays minimal: the pilot method (try the 3 cheapest moves, finish each
greedily, keep the best) up to 30 slots, plain greedy (cheapest move next) beyond.
"""

from __future__ import annotations

import functools
import math
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence

import numpy as np

from schemas.common import shelf_text
from schemas.sorter import ANY, Move, PlanReply, PlanRequest
from services.sorter import geometry
from services.sorter.paper import paper_sort

EMPTY = None
EXACT_MAX_SLOTS = 8  # travel is exact up to here; beyond, a heuristic keeps the move count minimal
PILOT_MAX_SLOTS = 30  # up to here the heuristic tries 3 moves per step (pilot method), beyond plain greedy
_PILOTS = 3
_VECTORIZE_ABOVE = 400  # compare a group of candidate moves with numpy when it has more pairs than this
_HUB = ("*",)  # the hub vertex of the "*" slots; a tuple, so no class string can equal it

Token = str | None
Shelf = tuple[Token, ...]
Dist = Sequence[Sequence[float]]


# ---------------------------------------------------------------------------------------------------
# Feasibility and the proven minimum


class _UnionFind:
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


def _describe(counts: Counter) -> str:
    return ", ".join(f"{n} x {cls!r}" for cls, n in sorted(counts.items()))


class _Spec:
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
            return f"the target needs more items than the shelf holds: missing {_describe(missing)}"
        if self.budget_empty < 0:
            extra = self.budget
            unknown = [c for c in extra if c not in self.fixed_counts]
            what = _describe(extra)
            if unknown:
                what += f"; not target classes: {', '.join(map(repr, sorted(unknown)))}"
            if not self.star:
                return f"the shelf holds items the target has no slot for: {what}"
            return f"{sum(extra.values())} items ({what}) must go to '*' slots, and the target has {len(self.star)}"
        return None

    def min_moves(self, state: Sequence[Token]) -> int:
        """M + C: the fewest moves from `state` (assuming the counts fit and an empty slot exists)."""
        uf = _UnionFind()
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
                    uf.union(cls, _HUB)
                    hub = True
            s, b = on_star[EMPTY], self.budget_empty
            if s != b or (hub and s >= 1 and b >= 1):
                uf.union(EMPTY, _HUB)
        return m + uf.closed()


def infeasibility(current: Sequence[Token], target: Sequence[Token]) -> str | None:
    """Why no sequence of moves turns `current` into `target`; None when one does."""
    if len(current) != len(target):
        return f"current has {len(current)} slots, target {len(target)}"
    spec = _Spec(current, target)
    problem = spec.count_problem()
    if problem:
        return problem
    if spec.empties == 0 and spec.min_moves(current) > 0:
        return "no empty slot: no item can move, and the shelf is not in the target arrangement"
    return None


def lower_bound(current: Sequence[Token], target: Sequence[Token]) -> int | None:
    """The fewest moves that reach `target`, or None if none do."""
    if infeasibility(current, target):
        return None
    return _Spec(current, target).min_moves(current)


# ---------------------------------------------------------------------------------------------------
# The moves that lie on some shortest plan


class _ArcGraph:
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


def _arcs_of(state: Sequence[Token], target: Sequence[Token]):
    """(arcs, mismatched items (slot, class, target), slots awaiting each class, empty slots)."""
    arcs: dict[tuple, int] = {}
    mismatched = []
    holes: dict[str, list[int]] = {}
    empties = []
    i = 0
    for c, t in zip(state, target):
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
        i += 1
    return arcs, mismatched, holes, empties


def _moves_fixed_target(state: Shelf, target: Shelf) -> list[tuple[int, int]]:
    """Every (src, dst) that lowers M + C by one, for a target without "*" (feasible instance)."""
    arcs, mismatched, holes, empties = _arcs_of(state, target)
    if not mismatched:
        return []
    graph = _ArcGraph(arcs)
    out = []
    for i, a, b in mismatched:
        if graph.closed(a):  # carry it to any empty slot: joins its component to EMPTY's
            out.extend((i, j) for j in empties)
        elif a in holes and graph.keeps_minimum(a, b):
            out.extend((i, j) for j in holes[a])
    return out


def _moves_any_target(spec: _Spec) -> Callable[[Shelf], list[tuple[int, int]]]:
    """Every (src, dst) that lowers the minimum by one, for any target (by evaluating each move)."""

    @functools.cache
    def h(state: Shelf) -> int:
        return spec.min_moves(state)

    def moves(state: Shelf) -> list[tuple[int, int]]:
        here = h(state)
        if here == 0:
            return []
        items = [i for i, x in enumerate(state) if x is not EMPTY]
        empties = [j for j, x in enumerate(state) if x is EMPTY]
        out = []
        for i in items:
            for j in empties:
                if h(_after(state, i, j)) == here - 1:
                    out.append((i, j))
        return out

    return moves


def _after(state: Shelf, src: int, dst: int) -> Shelf:
    s = list(state)
    s[dst], s[src] = s[src], EMPTY
    return tuple(s)


# ---------------------------------------------------------------------------------------------------
# Least travel among the shortest plans


def _exact(start: Shelf, moves_of: Callable[[Shelf], list[tuple[int, int]]], dist: Dist) -> list[tuple[int, int]]:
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
                c = dist[src][dst] + solve(_after(state, src, dst), dst)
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
        state, last = _after(state, *choice), choice[1]


class _Walk:
    """A shelf on its way to a target without "*", one move of a shortest plan at a time.

    Kept by arc type (class -> target class): whether a type of move keeps the minimum is decided
    once per type and step, and only for the cheapest candidates.
    """

    def __init__(self, start: Shelf, target: Shelf, dist: Dist):
        self.target, self.dist = target, dist
        self.dist_np = None  # the distances as an array, made when a large group of moves is compared
        self.state = list(start)
        arcs, mismatched, holes, empties = _arcs_of(start, target)
        self.arcs = Counter(arcs)
        self.items: dict[tuple, set[int]] = defaultdict(set)  # (class, target) -> slots of such items
        for i, c, t in mismatched:
            self.items[(c, t)].add(i)
        self.holes: dict[str, set[int]] = defaultdict(set, {c: set(v) for c, v in holes.items()})
        self.empties: set[int] = set(empties)
        self.last: int | None = None
        self.cost = 0.0
        self.plan: list[tuple[int, int]] = []

    def copy(self) -> "_Walk":
        other = object.__new__(_Walk)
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
        graph = _ArcGraph(self.arcs)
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
        if len(srcs) * len(dsts) <= _VECTORIZE_ABOVE:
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
        _dec(self.arcs, (a, b))
        self.empties.discard(dst)
        if t is not EMPTY:
            self.holes[t].discard(dst)
            _dec(self.arcs, (EMPTY, t))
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

    def finish_greedy(self) -> "_Walk":
        while self.items:
            _, src, dst = self.candidates(1)[0]
            self.apply(src, dst)
        return self


def _dec(counter: Counter, key) -> None:
    counter[key] -= 1
    if counter[key] <= 0:
        del counter[key]


def _heuristic(start: Shelf, target: Shelf, dist: Dist, pilots: int) -> list[tuple[int, int]]:
    """The pilot method: at each step try the `pilots` cheapest moves, finish each greedily, keep the
    move whose finished plan is shortest in travel (pilots=1: plain greedy, cheapest move first)."""
    walk = _Walk(start, target, dist)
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


def _fill_stars(current: Shelf, spec: _Spec, dist: Dist) -> Shelf:
    """A target without "*" that is as close as the "*" target itself (same minimum).

    Keeps what the closed form keeps; pairs the other "*" slots with the leftover classes so that the
    hub's components stay joined (a cycle through them), the remaining pairs by nearness of an item
    of that class.
    """
    target = list(spec.target)
    budget = Counter(spec.budget)
    budget[EMPTY] = spec.budget_empty
    unkept: list[int] = []
    for i in spec.star:
        c = current[i]
        if budget[c] > 0:
            budget[c] -= 1
            target[i] = c
        else:
            unkept.append(i)
    fills = [cls for cls, n in sorted(budget.items(), key=lambda kv: (kv[0] is None, kv[0] or "")) for _ in range(n)]
    if not unkept:
        return tuple(target)
    movable: dict = defaultdict(list)  # class -> slots of its items that will move
    for i, c in enumerate(current):
        if c is not EMPTY and c != target[i]:
            movable[c].append(i)

    uf = _UnionFind()
    for i in spec.fixed:
        if current[i] != spec.target[i]:
            uf.union(current[i], spec.target[i])
    roots = {uf.find(current[p]) for p in unkept} | {uf.find(y) for y in fills}
    empty_root = uf.find(EMPTY)
    if empty_root not in roots:
        # join EMPTY through the hub for free: an empty "*" slot that was kept takes a fill instead
        spare = next((i for i in spec.star if current[i] is EMPTY and target[i] is EMPTY), None)
        if spare is not None:
            unkept.append(spare)
            fills.append(EMPTY)
    by_root_x: dict = defaultdict(list)
    by_root_y: dict = defaultdict(list)
    for p in unkept:
        by_root_x[uf.find(current[p])].append(p)
    for y in fills:
        by_root_y[uf.find(y)].append(y)
    order = sorted(by_root_x, key=lambda r: min(by_root_x[r]))
    assert sorted(order, key=repr) == sorted(by_root_y, key=repr), "unbalanced hub"
    if len(order) > 1:  # one cycle through every component: slot of one <- class of the next
        for k, root in enumerate(order):
            nxt = order[(k + 1) % len(order)]
            target[by_root_x[root].pop(0)] = by_root_y[nxt].pop(0)

    # the rest within each component, nearest first: a slot gets a class whose movable item is near
    for root in order:
        slots, classes = by_root_x[root], Counter(by_root_y[root])
        pairs = []
        for p in slots:
            for y in classes:
                near = 0.0 if y is EMPTY else min((dist[p][q] for q in movable.get(y, ())), default=0.0)
                pairs.append((near, p, repr(y), y))
        pairs.sort()
        done: set[int] = set()
        for _, p, _, y in pairs:
            if p not in done and classes[y] > 0:
                target[p] = y
                classes[y] -= 1
                done.add(p)
    return tuple(target)


def optimal_moves(
    current: Sequence[Token],
    target: Sequence[Token],
    dist: Dist,
    exact_max_slots: int = EXACT_MAX_SLOTS,
    pilots: int | None = None,
) -> list[tuple[int, int]]:
    """A shortest plan, with the least travel when N <= exact_max_slots. The instance must be feasible."""
    start, goal = tuple(current), tuple(target)
    spec = _Spec(start, goal)
    if len(start) <= exact_max_slots:
        if spec.star:
            return _exact(start, _moves_any_target(spec), dist)
        return _exact(start, lambda s: _moves_fixed_target(s, goal), dist)
    if spec.star:
        goal = _fill_stars(start, spec, dist)
        assert _Spec(start, goal).min_moves(start) == spec.min_moves(start), "a filling that costs moves"
    if pilots is None:
        pilots = _PILOTS if len(start) <= PILOT_MAX_SLOTS else 1
    return _heuristic(start, goal, dist, pilots)


# ---------------------------------------------------------------------------------------------------
# The entry point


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
    bound = None if reason else _Spec(current, target).min_moves(current)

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
