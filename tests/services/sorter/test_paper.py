"""The paper's algorithm (strategy "paper"): reproduced as written, measured against the optimum."""

from __future__ import annotations

import itertools

import pytest

from schemas.common import parse_shelf
from schemas.sorter import PlanRequest
from services.sorter.paper import paper_sort
from services.sorter.planner import plan
from tests.services.sorter.brute import ANY, distances_to_goal, is_goal, line_positions, orbit, replay

PAPER_TARGET = ["R", "G", "B", None, None, None]


def request(current, target, strategy="paper") -> PlanRequest:
    current = parse_shelf(current) if isinstance(current, str) else list(current)
    target = parse_shelf(target) if isinstance(target, str) else list(target)
    positions = None if len(current) == 6 else line_positions(len(current))
    return PlanRequest(current=current, target=target, strategy=strategy, slot_positions=positions)


def paper(current, target):
    return plan(request(current, target))


def test_the_issue_example_takes_it_five_moves_where_three_suffice():
    reply = paper("G,B,_,R,_,_", "R,G,B,_,_,_")
    assert reply.feasible and reply.strategy == "paper" and reply.reason is None
    assert [(m.item, m.src, m.dst) for m in reply.moves] == [
        ("G", 0, 2),  # slot 0 holds G, not R: G to the first empty slot
        ("R", 3, 0),
        ("B", 1, 3),  # slot 1 holds B, not G
        ("G", 2, 1),
        ("B", 3, 2),
    ]
    assert reply.num_moves == 5 and reply.lower_bound == 3


def test_on_the_paper_case_it_needs_extra_moves_on_12_of_the_120_starts():
    starts = orbit(["R", "G", "B"], 6)
    dist = distances_to_goal(starts, tuple(PAPER_TARGET))
    extra = []
    for start in starts:
        reply = paper(start, PAPER_TARGET)
        assert reply.feasible, start  # with three distinct books and three empty slots it always ends sorted
        assert replay(start, [(m.item, m.src, m.dst) for m in reply.moves]) == PAPER_TARGET
        assert reply.lower_bound == dist[start]
        if reply.num_moves > dist[start]:
            extra.append(reply.num_moves - dist[start])
    assert len(extra) == 12
    assert sorted(set(extra)) == [1, 2]


def test_with_duplicates_it_can_end_in_a_wrong_shelf_and_says_so():
    # FINDBOOK finds the first R, which is the one already in place
    reply = paper("_,R,R", "R,R,_")
    assert not reply.feasible and reply.lower_bound == 1
    assert "ends in a wrong shelf _,R,R" in reply.reason
    assert [(m.src, m.dst) for m in reply.moves] == [(1, 0), (0, 1)]  # the moves as it makes them
    assert plan(request("_,R,R", "R,R,_", strategy="optimal")).num_moves == 1


def test_an_unknown_item_can_end_on_a_slot_that_must_be_empty():
    # it skips null target slots, so the X it parked on slot 2 stays there
    reply = paper("X,R,_", "R,*,_")
    assert not reply.feasible and "wrong shelf R,_,X" in reply.reason


def test_where_the_pseudocode_is_undefined_it_stops_and_says_so():
    missing = paper("R,_,_", "R,G,_")
    assert not missing.feasible and "FINDBOOK('G') for slot 1 found no such book" in missing.reason
    assert missing.lower_bound is None and "instance is infeasible" in missing.reason
    full = paper("G,R", "R,G")
    assert not full.feasible and "FINDEMPTYSPOTS for slot 0 found no empty slot" in full.reason
    assert full.moves == []
    sorted_full = paper("R,R,R", "R,R,R")  # already sorted, but slot 1 finds the R of slot 0 first
    assert not sorted_full.feasible and "FINDEMPTYSPOTS for slot 1" in sorted_full.reason


@pytest.mark.parametrize("n, every", [(3, 1), (4, 7), (5, 101)])
def test_it_never_crashes_and_never_claims_a_wrong_plan(n, every):
    """Current/target pairs over a few classes (duplicates, unknown X, null, "*"), all of them for n = 3,
    every 7th / 101st for n = 4 / 5: a valid reply; feasible only if its moves reach the target; when it
    runs to the end, feasible exactly if they do (when it stops at an undefined step, it is not feasible,
    even on a shelf that was already sorted: R,R,R -> R,R,R asks FINDEMPTYSPOTS on a full shelf)."""
    pairs = itertools.product(
        itertools.product(["R", "G", "X", None], repeat=n), itertools.product(["R", "G", None, ANY], repeat=n)
    )
    for current, target in itertools.islice(pairs, 0, None, every):
        reply = paper(current, target)
        final = replay(current, [(m.item, m.src, m.dst) for m in reply.moves])
        if reply.feasible:
            assert is_goal(final, target) and reply.reason is None, (current, target)
        elif "paper algorithm stops" not in reply.reason:  # it ran to the end: then the shelf is wrong
            assert not is_goal(final, target) and "wrong shelf" in reply.reason, (current, target)


def test_paper_sort_is_the_literal_algorithm():
    result = paper_sort(["B", "R", None], ["R", "B", None])
    # slot 0 wants R (at 1): slot 0 busy -> B to the first empty (2), R 1->0; slot 1 wants B (at 2) -> 2->1
    assert result.moves == [("B", 0, 2), ("R", 1, 0), ("B", 2, 1)]
    assert result.shelf == ["R", "B", None] and result.failure is None
