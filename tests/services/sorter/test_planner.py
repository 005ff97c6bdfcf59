"""The optimal planner against brute force: fewest moves (BFS over shelf states), then least travel.

Ground truth is tests/services/sorter/brute.py, which knows nothing of the planner's theory.
"""

from __future__ import annotations

import itertools
import math
import random
from collections import Counter

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas.common import parse_shelf, shelf_text
from schemas.sorter import PlanRequest
from services.sorter.bounds import SortGoal
from services.sorter.geometry import default_slot_positions, distance_matrix, travel
from services.sorter.planner import (
    infeasibility,
    lower_bound,
    optimal_moves,
    plan,
)
from services.sorter.shortest import moves_any_target, moves_fixed_target
from sonrt.config import load_cell_config
from tests.services.sorter.brute import (
    ANY,
    distances_to_goal,
    is_goal,
    least_travel,
    orbit,
    replay,
    replay_pairs,
    shortest_plan_moves,
)

PAPER_TARGET = ("R", "G", "B", None, None, None)
DETERMINISTIC = settings(derandomize=True, database=None, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def random_positions(n: int, seed: int) -> list[tuple[float, float, float]]:
    rng = random.Random(seed)
    return [(rng.uniform(0.3, 0.7), rng.uniform(-0.4, 0.4), rng.uniform(0.1, 0.5)) for _ in range(n)]


def check_reply(current, target, expected_moves, positions=None):
    """plan() agrees with the BFS optimum `expected_moves` (None: unreachable) and its plan is real."""
    positions = positions or random_positions(len(current), seed=len(current))
    reply = plan(PlanRequest(current=list(current), target=list(target), slot_positions=positions))
    where = f"{shelf_text(current)} -> {shelf_text(target)}"
    if expected_moves is None:
        assert not reply.feasible and reply.moves == [] and reply.reason, where
        assert reply.lower_bound is None, where
        return reply
    assert reply.feasible and reply.reason is None, f"{where}: {reply.reason}"
    assert reply.num_moves == reply.lower_bound == expected_moves == len(reply.moves), where
    assert is_goal(replay(current, [(m.item, m.src, m.dst) for m in reply.moves]), target), where
    return reply


# ---------------------------------------------------------------------------------------------------
# The paper's case


def test_issue_example():
    reply = plan(PlanRequest(current=parse_shelf("G,B,_,R,_,_"), target=parse_shelf("R,G,B,_,_,_")))
    assert [(m.item, m.src, m.dst) for m in reply.moves] == [("B", 1, 2), ("G", 0, 1), ("R", 3, 0)]
    assert reply.num_moves == reply.lower_bound == 3 and reply.strategy == "optimal"
    # carries B 1->2 (one pitch), G 0->1 (one pitch), R 3->0 (one row up); transits 2->0 (two pitches)
    # and 1->3 (one pitch across, one row down). The cell config: 15 cm pitch, rows 30 cm apart.
    shelf = load_cell_config().shelf
    pitch, row = shelf.slot_pitch, shelf.row_board_z[0] - shelf.row_board_z[1]
    expected = pitch + 2 * pitch + pitch + math.hypot(pitch, row) + row
    assert reply.travel_m == pytest.approx(expected, abs=1e-6)


def test_every_start_of_the_paper_case_is_minimal_in_moves_then_travel():
    starts = orbit(["R", "G", "B"], 6)
    assert len(starts) == 120
    dist = distances_to_goal(starts, PAPER_TARGET)
    d = distance_matrix(default_slot_positions())
    for start in starts:
        reply = check_reply(start, PAPER_TARGET, dist[start], default_slot_positions())
        assert reply.travel_m == pytest.approx(least_travel(start, dist, d), abs=1e-6), shelf_text(start)


# ---------------------------------------------------------------------------------------------------
# Exhaustive: every start, 3-4 distinct or repeated classes, up to 8 slots, targets with null and "*"

PATTERNS = ["RGB", "RRG", "RRR", "RGBY", "RRGB", "RRGG", "RRRG", "RRRR"]
SAMPLE = 200  # starts per (items, target) where the arrangements are more (all of them below)


def targets_for(items: str, n: int) -> list[tuple]:
    """Feasible and infeasible targets for these items on n slots, chosen deterministically."""
    base = list(items) + [None] * (n - len(items))
    rng = random.Random(f"{items}/{n}")
    out = [tuple(base)]  # packed to the left
    for _ in range(2):  # scattered; then some slots "don't care"
        shuffled = base[:]
        rng.shuffle(shuffled)
        out.append(tuple(shuffled))
    starred = list(out[-1])
    for k in rng.sample(range(n), max(1, n // 3)):
        starred[k] = ANY
    out.append(tuple(starred))
    out.append(tuple(ANY if t is None else t for t in out[1]))  # every empty slot "*"
    out.append(tuple(["Y" if items[0] != "Y" else "R"] + base[1:]))  # a class count that does not fit
    if n > len(items):
        out.append(tuple([*base[:-1], items[0]]))  # one item more than the shelf holds
    return out


def targets_with_unknown(items: str, n: int) -> list[tuple]:
    """Targets for items with one unknown class "X" on n slots: "X" can only go to a "*" slot."""
    sub = targets_for(items.replace("X", ""), n - 1)
    return [t + (ANY,) for t in sub] + [t + (None,) for t in sub[:4]]


def families():
    for items in PATTERNS:
        for n in range(len(items), 9):
            yield items, n
        yield items + "X", min(len(items) + 3, 8)  # an unknown class: only a "*" slot can take it


@pytest.mark.parametrize("items, n", list(families()), ids=lambda v: str(v))
def test_exhaustive_against_bfs(items, n):
    states = orbit(list(items), n)
    targets = targets_with_unknown(items, n) if "X" in items else targets_for(items, n)
    rng = random.Random(f"starts/{items}/{n}")
    for target in targets:
        dist = distances_to_goal(states, target)
        starts = states if len(states) <= SAMPLE else rng.sample(states, SAMPLE)
        for start in starts:
            check_reply(start, target, dist.get(start))


def test_a_full_shelf_is_feasible_only_when_sorted():
    assert check_reply(("R", "G", "B"), ("R", "G", "B"), 0).moves == []
    reply = check_reply(("G", "R", "B"), ("R", "G", "B"), None)
    assert "no empty slot" in reply.reason
    # "*" does not help when nothing can move, but a shelf already fitting its target is done
    assert check_reply(("G", "R"), (ANY, "R"), 0).num_moves == 0
    assert "no empty slot" in check_reply(("G", "R"), ("R", ANY), None).reason


@pytest.mark.parametrize(
    "current, target, words",
    [
        ("R,G,_", "R,R,_", "missing 1 x 'R'"),
        ("R,G,X,_", "R,G,_,_", "no slot for: 1 x 'X'; not target classes: 'X'"),
        ("R,X,X,_", "R,*,_,_", "2 items (2 x 'X'; not target classes: 'X') must go to '*' slots, and the target has 1"),
        ("R,R,_", "R,_,_", "no slot for: 1 x 'R'"),
        ("G,R", "R,G", "no empty slot"),
    ],
)
def test_infeasible_reasons_say_why(current, target, words):
    reason = infeasibility(parse_shelf(current), parse_shelf(target))
    assert reason and words in reason
    assert lower_bound(parse_shelf(current), parse_shelf(target)) is None


# ---------------------------------------------------------------------------------------------------
# Least travel: exact for N <= 8 against every shortest plan


def travel_cases():
    rng = random.Random(7)
    for n in range(3, 9):
        for items in ("RGB", "RRG", "RGBY", "RRGB", "RRGG", "RGX"):
            if len(items) > n:
                continue
            base = list(items) + [None] * (n - len(items))
            for _ in range(2):
                target = base[:]
                rng.shuffle(target)
                if "X" in items or rng.random() < 0.5:
                    target = [ANY if t == "X" or rng.random() < 0.25 else t for t in target]
                yield items, n, tuple(target)


@pytest.mark.parametrize("items, n, target", list(travel_cases()), ids=lambda v: str(v))
def test_travel_is_least_among_shortest_plans(items, n, target):
    states = orbit(list(items), n)
    dist = distances_to_goal(states, target)
    positions = random_positions(n, seed=n)
    d = distance_matrix(positions)
    starts = [s for s in states if s in dist]
    for start in random.Random(str(target)).sample(starts, min(25, len(starts))):
        reply = check_reply(start, target, dist[start], positions)
        assert reply.travel_m == pytest.approx(least_travel(start, dist, d), abs=1e-6), shelf_text(start)


def test_travel_counts_carry_and_transit_but_not_the_first_approach():
    d = [[0.0, 1.0, 2.0], [1.0, 0.0, 1.0], [2.0, 1.0, 0.0]]
    assert travel([(0, 1)], d) == 1.0
    assert travel([(0, 1), (2, 0)], d) == 1.0 + 1.0 + 2.0  # carry, transit 1->2, carry


# ---------------------------------------------------------------------------------------------------
# The theory behind it: the moves the planner considers are exactly those of shortest plans


@pytest.mark.parametrize("items, n", [("RGB", 6), ("RRG", 5), ("RRGB", 6), ("RGBY", 5), ("RRGG", 6), ("RRRG", 5)])
def test_moves_of_shortest_plans_are_exactly_those_of_bfs(items, n):
    states = orbit(list(items), n)
    for target in targets_for(items, n)[:5]:
        dist = distances_to_goal(states, target)
        goal = SortGoal(states[0], target)
        generic = moves_any_target(goal)
        for state in states:
            if state not in dist:
                continue
            expected = shortest_plan_moves(state, dist)
            assert set(generic(state)) == expected, (state, target)
            if ANY not in target:
                assert set(moves_fixed_target(state, target)) == expected, (state, target)


@pytest.mark.parametrize("pilots", [1, 3])
@pytest.mark.parametrize("items, n", [("RGB", 6), ("RRGB", 6), ("RGBY", 7), ("RRGG", 7), ("RRRG", 6), ("RGBX", 7)])
def test_the_heuristic_for_large_shelves_keeps_the_fewest_moves(items, n, pilots):
    """The N > 8 path (greedy or pilot, and its filling of "*" slots), forced on small shelves."""
    states = orbit(list(items), n)
    d = distance_matrix(random_positions(n, seed=1))
    targets = targets_with_unknown(items, n) if "X" in items else targets_for(items, n)
    for target in targets:
        dist = distances_to_goal(states, target)
        for start in random.Random(str(target)).sample(states, min(60, len(states))):
            if start not in dist:
                continue
            moves = optimal_moves(start, target, d, exact_max_slots=0, pilots=pilots)
            assert len(moves) == dist[start], (start, target)
            assert is_goal(replay_pairs(start, moves), target), (start, target)


# ---------------------------------------------------------------------------------------------------
# Larger shelves: properties (hypothesis, deterministic)


def fewest_moves_no_star(current, target) -> int:
    """M + C, written again from the issue's definition (no "*")."""
    parent = {}

    def find(x):
        parent.setdefault(x, x)
        while parent[x] != x:
            x = parent[x]
        return x

    m = 0
    for c, t in zip(current, target):
        if c != t:
            parent[find(c)] = find(t)
            m += c is not None
    roots = {find(v) for v in list(parent)}
    return m + len(roots - ({find(None)} if None in parent else set()))


def fewest_moves_any(current, target) -> int:
    """Min over every filling of the "*" slots of M + C (brute force over the fillings)."""
    stars = [i for i, t in enumerate(target) if t == ANY]
    fixed = Counter(t for t in target if t not in (None, ANY))
    left = Counter(c for c in current if c is not None) - fixed
    fill = list(left.elements()) + [None] * (len(stars) - sum(left.values()))
    best = None
    for perm in set(itertools.permutations(fill)):
        full = list(target)
        for i, v in zip(stars, perm):
            full[i] = v
        value = fewest_moves_no_star(current, full)
        best = value if best is None else min(best, value)
    return best


@st.composite
def shelves(draw, min_n=9, max_n=120, max_stars=4):
    n = draw(st.integers(min_n, max_n))
    classes = "RGBYK"[: draw(st.integers(1, 5))]
    k = draw(st.integers(0, n - 1))  # at least one empty slot: every such instance is feasible
    items = draw(st.lists(st.sampled_from(classes), min_size=k, max_size=k))
    unknown = draw(st.integers(0, min(2, max_stars, k)))
    items[:unknown] = ["X"] * unknown
    layout = items + [None] * (n - k)
    target = list(draw(st.permutations(layout)))
    current = list(draw(st.permutations(layout)))
    stars = draw(st.sets(st.integers(0, n - 1), max_size=max_stars - unknown))
    stars |= {i for i, t in enumerate(target) if t == "X"}
    for i in stars:
        target[i] = ANY
    return current, target


@settings(DETERMINISTIC, max_examples=300)
@given(shelves())
def test_larger_shelves_reach_the_target_in_the_fewest_moves(instance):
    current, target = instance
    n = len(current)
    positions = [(0.5, 0.15 * (k % 10), 0.3 * (k // 10)) for k in range(n)]
    reply = plan(PlanRequest(current=current, target=target, slot_positions=positions))
    assert reply.feasible, reply.reason
    assert reply.num_moves == reply.lower_bound == fewest_moves_any(current, target)
    assert is_goal(replay(current, [(m.item, m.src, m.dst) for m in reply.moves]), target)
    pairs = [(m.src, m.dst) for m in reply.moves]
    assert reply.travel_m == pytest.approx(travel(pairs, distance_matrix(positions)), abs=1e-5)


@settings(DETERMINISTIC, max_examples=150)
@given(
    st.integers(1, 12).flatmap(
        lambda n: st.tuples(
            st.lists(st.sampled_from(["R", "G", "X", None]), min_size=n, max_size=n),
            st.lists(st.sampled_from(["R", "G", None, ANY]), min_size=n, max_size=n),
        )
    )
)
def test_feasible_exactly_when_the_counts_fit_and_something_can_move(instance):
    current, target = instance
    have = Counter(c for c in current if c is not None)
    fixed = Counter(t for t in target if t not in (None, ANY))
    extra = have - fixed
    fits = all(have[c] >= n for c, n in fixed.items()) and sum(extra.values()) <= target.count(ANY)
    feasible = fits and (None in current or is_goal(current, target))
    reply = plan(PlanRequest(current=current, target=target, slot_positions=random_positions(len(current), 0)))
    assert reply.feasible == feasible, reply.reason
    if feasible:
        assert is_goal(replay(current, [(m.item, m.src, m.dst) for m in reply.moves]), target)
        assert reply.num_moves == reply.lower_bound
    else:
        assert reply.moves == [] and reply.lower_bound is None and reply.reason


def test_a_hundred_slots_with_three_classes_plans_the_fewest_moves():
    rng = random.Random(100)
    items = [rng.choice("RGB") for _ in range(80)]
    target = sorted(items) + [None] * 20
    current = target[:]
    rng.shuffle(current)
    positions = [(0.5, 0.15 * (k % 10), 0.3 * (k // 10)) for k in range(100)]
    reply = plan(PlanRequest(current=current, target=target, slot_positions=positions))
    assert reply.num_moves == reply.lower_bound == fewest_moves_no_star(current, target)
    assert replay(current, [(m.item, m.src, m.dst) for m in reply.moves]) == target


# ---------------------------------------------------------------------------------------------------
# The entry point and the CLI helper


def test_positions_come_from_the_request_else_the_given_default_else_the_cell_config():
    req = PlanRequest(current=["G", None], target=[None, "G"])
    with pytest.raises(ValueError, match="slot_positions"):
        plan(req)  # the cell config's shelf has 6 slots
    assert plan(req, [(0, 0, 0), (0, 2, 0)]).travel_m == pytest.approx(2.0)
    with_positions = req.model_copy(update={"slot_positions": [(0, 0, 0), (3, 4, 0)]})
    assert plan(with_positions, [(0, 0, 0), (0, 2, 0)]).travel_m == pytest.approx(5.0)
    six = PlanRequest(current=["G", None, None, None, None, None], target=[None, None, None, "G", None, None])
    shelf = load_cell_config().shelf
    assert plan(six).travel_m == pytest.approx(shelf.row_board_z[0] - shelf.row_board_z[1])  # one row down


def test_plans_are_deterministic():
    req = PlanRequest(current=parse_shelf("B,_,R,G,_,R"), target=parse_shelf("R,R,G,B,_,_"))
    assert plan(req) == plan(req)
