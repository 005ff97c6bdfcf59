"""The simulated person's fixes for a job that needs help, from truth (pure)."""

from __future__ import annotations

from schemas.sim import BookTruth, SimDisturb, SimTruth
from sonrt.config import load_cell_config
from sonrt_tools.evaluation.trials import person_fixes

SHELF = load_cell_config().shelf
TARGET = ["R", "G", "B", None, None, None]


def truth(layout, books) -> SimTruth:
    return SimTruth(layout=layout, books=books, sim_time=0.0, camera_mount={"xyz": (0, 0, 0), "rpy": (0, 0, 0)})


def book(color, slot, position, upright=True) -> BookTruth:
    return BookTruth(id=f"book_{color.lower()}", color=color, position=position, slot=slot, upright=upright)


def test_a_dropped_book_goes_back_to_the_empty_slot_the_target_wants_it_in():
    x, y, z = SHELF.slot_floor(1)
    books = [book("R", 0, SHELF.slot_floor(0)), book("G", None, (0.3, 0.4, 0.02)), book("B", 2, SHELF.slot_floor(2))]
    assert person_fixes(truth(["R", None, "B", None, None, None], books), TARGET, SHELF) == [
        SimDisturb(action="return", dst=1, cls="G")
    ]


def test_a_lying_book_is_set_upright_in_the_slot_it_lies_in_and_a_taken_one_goes_where_there_is_room():
    lying = SHELF.slot_floor(4)
    books = [
        book("R", None, (-0.8, -1.0, 0.1)),
        book("G", None, (lying[0], lying[1], lying[2] + 0.02), upright=False),
        book("B", 2, SHELF.slot_floor(2)),
    ]
    layout = [None, None, "B", None, None, None]
    assert person_fixes(truth(layout, books), TARGET, SHELF) == [
        SimDisturb(action="return", dst=4, cls="G"),
        SimDisturb(action="return", dst=0, cls="R"),
    ]


def test_books_the_target_has_no_place_for_are_taken_away_from_the_slots_that_want_another():
    books = [
        book("R", 0, SHELF.slot_floor(0)),
        book("G", 1, SHELF.slot_floor(1)),
        book("B", 2, SHELF.slot_floor(2)),
        book("R", 4, SHELF.slot_floor(4)),
        book("grey", 5, SHELF.slot_floor(5)),
    ]
    layout = ["R", "G", "B", None, "R", "grey"]
    assert person_fixes(truth(layout, books), TARGET, SHELF) == [
        SimDisturb(action="take", src=4),
        SimDisturb(action="take", src=5),
    ]
