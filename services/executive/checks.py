"""The job's pure judgements: does the gripper hold a book, which books left the shelf, how does a scan
differ from what was expected, and where the books stand for the motions' collision checks."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from schemas.common import Token
from schemas.config import BookConfig
from services.executive.cell import GraspResult, Obstacle, ShelfScan


def book_thicknesses(books: Sequence[BookConfig]) -> dict[str, tuple[float, ...]]:
    """Class -> the thicknesses of the books of that class (the width the gripper closes to)."""
    out: dict[str, set[float]] = {}
    for book in books:
        out.setdefault(book.cls, set()).add(book.size[0])
    return {cls: tuple(sorted(widths)) for cls, widths in out.items()}


def width_problem(width: float, thicknesses: Sequence[float], tolerance: float) -> str | None:
    """Why a gripper width does not show a book of one of these thicknesses between the fingers."""
    mm = width * 1000
    expected = "/".join(f"{t * 1000:.0f}" for t in thicknesses)
    if width < min(thicknesses) - tolerance:
        return f"the fingers closed to {mm:.1f} mm: no book between them (expected {expected} mm)"
    if width > max(thicknesses) + tolerance:
        return f"the gripper stayed open at {mm:.1f} mm (expected {expected} mm)"
    if all(abs(width - t) > tolerance for t in thicknesses):
        return f"width {mm:.1f} mm matches no book of this class ({expected} mm)"
    return None


def grasp_problem(result: GraspResult, thicknesses: Sequence[float], tolerance: float) -> str | None:
    """A grasp holds when the gripper closed on an object and, after the lift, is still as wide as the book."""
    if result.stopped is not None:  # whether the fingers had closed on the book, only the width tells
        problem = width_problem(result.width, thicknesses, tolerance)
        return None if problem is None else f"the pick was stopped ({result.stopped}) and {problem}"
    if not result.holding:
        return "the gripper closed on nothing it could hold"
    problem = width_problem(result.width, thicknesses, tolerance)
    return None if problem is None else f"after the lift {problem}"


def lost_books(inventory: Counter, scan: ShelfScan) -> list[str]:
    """Classes (with repeats) of books seen at the start that are in no slot now."""
    return sorted((inventory - Counter(s for s in scan.slots if s is not None)).elements())


def scan_difference(scan: ShelfScan, expected: Sequence[Token]) -> str | None:
    diffs = [
        f"slot {k} shows {s or 'nothing'}, expected {e or 'empty'}"
        for k, (s, e) in enumerate(zip(scan.slots, expected))
        if s != e
    ]
    return "; ".join(diffs) or None


class BooksOnTheShelf:
    """Where the job believes the books stand, for the collision checks of every motion: each row as its
    last scan saw it, less the book the hand took, plus a book the hand set down (until a scan shows it)."""

    def __init__(self, slots_per_row: int):
        self.slots_per_row = slots_per_row
        self._books: dict[int, Obstacle] = {}

    def seen(self, scan: ShelfScan, rows: Sequence[int]) -> None:
        """What a capture of `rows` showed replaces what was believed there."""
        for slot in [k for k in self._books if k // self.slots_per_row in rows]:
            del self._books[slot]
        for slot, center in scan.centroids.items():
            if slot // self.slots_per_row in rows:
                self._books[slot] = Obstacle(center, scan.sizes[slot])

    def picked(self, slot: int) -> Obstacle | None:
        return self._books.pop(slot, None)

    def placed(self, slot: int, book: Obstacle) -> None:
        self._books[slot] = book

    def obstacles(self, *leave_out: int) -> list[Obstacle]:
        return [book for slot, book in sorted(self._books.items()) if slot not in leave_out]
