"""The paper's sorting algorithm (Algorithm 2, SORTBOOKS), reproduced for comparison only.

Literal reading of the pseudocode, generalized from 6 slots to N:

    for target_pos in 0 .. N-1:
        target_color <- target_order[target_pos]
        if target_color = None: continue
        current_pos <- FINDBOOK(target_color)         # first slot holding that color, else -1
        if current_pos = target_pos: continue
        if shelf[target_pos] = None: MOVEBOOK(current_pos, target_pos)
        else:
            temp_pos <- FINDEMPTYSPOTS()[0]            # lowest-numbered empty slot
            MOVEBOOK(target_pos, temp_pos)
            MOVEBOOK(current_pos, target_pos)

It is not minimal (on target R,G,B,_,_,_ it needs extra moves on 12 of the 120 starts), and with
duplicate or unknown classes it can end in a wrong shelf. Where the pseudocode is undefined we stop
instead of guessing, and say so in `failure`:
- FINDBOOK returns -1 (no book of that color on the shelf): MOVEBOOK(-1, ...) is undefined;
- FINDEMPTYSPOTS returns nothing (a full shelf): empty_spots[0] is undefined.
The paper has no "*" slot; we skip one as it skips None (a don't-care slot asks for nothing).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from schemas.sorter import ANY


@dataclass
class PaperResult:
    moves: list[tuple[str, int, int]] = field(default_factory=list)  # (item, src, dst)
    shelf: list[str | None] = field(default_factory=list)  # where the algorithm leaves the shelf
    failure: str | None = None  # the pseudocode step that is undefined here, if it stopped at one


def paper_sort(current: Sequence[str | None], target: Sequence[str | None]) -> PaperResult:
    shelf = list(current)
    result = PaperResult(shelf=shelf)

    def find_book(color: str) -> int:
        for i, item in enumerate(shelf):
            if item == color:
                return i
        return -1

    def move_book(source: int, destination: int) -> None:
        book = shelf[source]
        shelf[source] = None
        shelf[destination] = book
        result.moves.append((book, source, destination))

    for target_pos, target_color in enumerate(target):
        if target_color is None or target_color == ANY:
            continue
        current_pos = find_book(target_color)
        if current_pos == -1:
            result.failure = f"FINDBOOK({target_color!r}) for slot {target_pos} found no such book"
            break
        if current_pos == target_pos:
            continue
        if shelf[target_pos] is None:
            move_book(current_pos, target_pos)
        else:
            empty_spots = [i for i, item in enumerate(shelf) if item is None]
            if not empty_spots:
                result.failure = f"FINDEMPTYSPOTS for slot {target_pos} found no empty slot"
                break
            temp_pos = empty_spots[0]
            move_book(target_pos, temp_pos)
            move_book(current_pos, target_pos)
    return result
