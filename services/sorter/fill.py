"""Targets with "*" (don't care) slots: the filling of the "*" slots that keeps the fewest moves, as a
fixed target the search can plan for.
"""

from __future__ import annotations

from collections import Counter, defaultdict

from services.sorter.bounds import EMPTY, Dist, Shelf, SortGoal, UnionFind


def fill_stars(current: Shelf, goal: SortGoal, dist: Dist) -> Shelf:
    """A target without "*" that is as close as the "*" target itself (same minimum).

    Keeps what the closed form keeps; pairs the other "*" slots with the leftover classes so that the
    hub's components stay joined (a cycle through them), the remaining pairs by nearness of an item
    of that class.
    """
    target = list(goal.target)
    budget = Counter(goal.budget)
    budget[EMPTY] = goal.budget_empty
    unkept: list[int] = []
    for i in goal.star:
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

    uf = UnionFind()
    for i in goal.fixed:
        if current[i] != goal.target[i]:
            uf.union(current[i], goal.target[i])
    roots = {uf.find(current[p]) for p in unkept} | {uf.find(y) for y in fills}
    empty_root = uf.find(EMPTY)
    if empty_root not in roots:
        # join EMPTY through the hub for free: an empty "*" slot that was kept takes a fill instead
        spare = next((i for i in goal.star if current[i] is EMPTY and target[i] is EMPTY), None)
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
    for root in order:
        _pair_nearest(target, by_root_x[root], Counter(by_root_y[root]), movable, dist)
    return tuple(target)


def _pair_nearest(target: list, slots: list[int], classes: Counter, movable: dict, dist: Dist) -> None:
    """The rest within one component, nearest first: a slot (in `target`) gets a class whose movable
    item is near."""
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
