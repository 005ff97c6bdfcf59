"""The sort's rules for what a person must do: the target as far as the books on the shelf allow it
(and, for the rest, what to put in or take away), and what the robot cannot fix at all (a lying book, a
shelf perception cannot read). No robot here: pure functions of the shelf and the target."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from schemas.common import Token
from schemas.executive import UNKNOWN_OBJECT
from schemas.sorter import ANY
from schemas.target import TargetToken
from services.executive.cell import ShelfScan


class NeedsHelp(Exception):
    """What only a person can fix (a book off the shelf, a lying book): the job waits in needs_help."""


def reachable_target(
    wanted_target: Sequence[TargetToken], slots: Sequence[Token]
) -> tuple[list[TargetToken], list[str]]:
    """The target as far as the books on the shelf allow it, and what a person must do for the rest:
    a target slot whose class has too few books stays empty (where the person puts the missing book),
    an extra book the target has no slot for is left where it stands (for the person to take away)."""
    target = list(wanted_target)
    notes = _unknown_objects(target, slots)
    present = Counter(s for s in slots if s is not None and s != UNKNOWN_OBJECT)
    wanted = Counter(t for t in target if t is not None and t != ANY)
    notes += _missing_books(target, slots, wanted - present)
    surplus = present - wanted
    room = sum(1 for t in target if t == ANY)
    if sum(surplus.values()) > room:
        notes += _surplus_books(target, slots, surplus)
    return target, notes


def _unknown_objects(target: list[TargetToken], slots: Sequence[Token]) -> list[str]:
    """An object of no known color is left where it stands (`target` says so there)."""
    notes = []
    for k in [k for k, token in enumerate(slots) if token == UNKNOWN_OBJECT]:  # left where it stands
        wanted_there, target[k] = target[k], UNKNOWN_OBJECT
        if wanted_there is None:
            notes.append(f"slot {k} holds an object of no known color (left in place): take it away and resume")
        elif wanted_there != ANY:
            notes.append(
                f"slot {k} holds an object of no known color where the target wants {wanted_there}: take it away and resume"
            )
    return notes


def _missing_books(target: list[TargetToken], slots: Sequence[Token], missing: Counter) -> list[str]:
    """A target slot whose class has too few books stays empty (in `target`): a person puts one there."""
    notes = []
    for cls, count in missing.items():
        open_slots = [k for k, t in enumerate(target) if t == cls and slots[k] != cls][-count:]
        for k in open_slots:
            target[k] = None
        where = ", ".join(map(str, open_slots))
        notes.append(
            f"{count} {cls} book{'s' if count > 1 else ''} not on the shelf: put {'them' if count > 1 else 'it'} in slot {where} (or anywhere on the shelf) and resume"
        )
    return notes


def _surplus_books(target: list[TargetToken], slots: Sequence[Token], surplus: Counter) -> list[str]:
    """An extra book the target has no slot for stays, or goes, where the target leaves a slot empty
    (in `target`: any there): a person takes it from there."""
    notes = []
    for cls, count in surplus.items():
        standing = [k for k, s in enumerate(slots) if s == cls and target[k] in (None, ANY)]
        empty = [k for k, t in enumerate(target) if t is None and slots[k] is None]
        chosen = list(dict.fromkeys(standing + empty + [k for k, t in enumerate(target) if t is None]))[:count]
        for k in chosen:
            target[k] = ANY
        if standing:
            where = f"in slot {', '.join(map(str, standing[:count]))}"
        else:
            where = f"(set down in slot {', '.join(map(str, chosen))}, where the target wants nothing)"
        notes.append(f"the target has no place for the {cls} book {where}: take it away and resume")
    return notes


def check_usable(scan: ShelfScan) -> None:
    """What the robot cannot fix: a lying book (no primitive of a parallel hand reaching in from the
    front can stand one up: it lies on its broad face, 35 mm high, and a level grasp would need a
    finger under it), or a shelf perception cannot resolve: the job waits for a person."""
    if scan.lying:
        where = "; ".join(f"a {cls} book lies on its side in slot {k}" for k, cls in sorted(scan.lying.items()))
        raise NeedsHelp(f"{where}: this hand cannot stand it up; set it upright and resume")
    if scan.problems:
        raise NeedsHelp("the shelf cannot be read: " + "; ".join(scan.problems) + "; clear it up and resume")
