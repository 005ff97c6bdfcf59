"""A scripted in-memory cell for the executive's pure-logic tests.

It keeps a shelf of tokens as the world, answers scans from it, and lets a test script what goes
wrong: grasps that fail, books dropped in transit, a person moving a book, services disappearing,
a cancel that arrives during a motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

from schemas.sorter import ANY, Move
from services.executive.job import DependencyLost, GraspResult, Plan, ShelfScan, StepFailed

THICKNESS = 0.035
OPEN_WIDTH = 0.08
SLOTS_PER_ROW = 3


def greedy_plan(current: Sequence[str | None], target: Sequence[str | None]) -> Plan:
    """A small planner for the fake (the real sorter is a separate service): put a misplaced book
    straight into an empty slot that wants it, else park one in a slot that may stay empty."""
    shelf, moves = list(current), []

    def misplaced(j: int) -> bool:
        return shelf[j] is not None and target[j] not in (ANY, shelf[j])

    for _ in range(4 * len(shelf)):
        if all(misplaced(j) is False for j in range(len(shelf))) and all(
            shelf[k] == t for k, t in enumerate(target) if t is not None and t != ANY
        ):
            return Plan(True, tuple(moves))
        direct = [(j, k) for k, t in enumerate(target) if shelf[k] is None for j in range(len(shelf)) if misplaced(j) and shelf[j] == t]
        parking = [k for k, s in enumerate(shelf) if s is None and target[k] in (None, ANY)]
        if direct:
            src, dst = direct[0]
        elif parking and any(misplaced(j) for j in range(len(shelf))):
            src, dst = next(j for j in range(len(shelf)) if misplaced(j)), parking[0]
        else:
            return Plan(False, (), "no book can move towards the target")
        moves.append(Move(item=shelf[src], src=src, dst=dst))
        shelf[dst], shelf[src] = shelf[src], None
    return Plan(False, (), "the fake planner did not converge")


def slot_center(slot: int) -> tuple[float, float, float]:
    row, col = divmod(slot, SLOTS_PER_ROW)
    return (0.525, 0.15 - 0.15 * col, 0.52 - 0.3 * row)


@dataclass
class FakeCell:
    shelf: list[str | None]
    failing_grasps: dict[int, int] = field(default_factory=dict)  # slot -> grasps there that close on nothing
    slip_after_lift: dict[int, int] = field(default_factory=dict)  # slot -> grasps whose book slips during the lift
    drops: dict[int, int | None] = field(default_factory=dict)  # place number -> slot the book falls into (None: off the shelf)
    lose_after_grasp: str | None = None  # this service disappears once the book is in the hand
    on_place: Callable[["FakeCell", int], None] | None = None  # called after the n-th place (0-based)
    # place number -> "before" the release (the collision reflex stops the carry), "refused" (the arm refuses
    # the trajectory, the book still held) or "after" the release (the retreat is blocked)
    stopped_places: dict[int, str] = field(default_factory=dict)
    on_call: Callable[["FakeCell", str], None] | None = None  # called at the start of every primitive
    missing: set[str] = field(default_factory=set)
    comes_back: bool = True
    plan_reply: Plan | None = None  # a fixed sorter answer instead of the greedy planner
    anomalies: tuple[str, ...] = ()
    calls: list[str] = field(default_factory=list)
    plans: list[tuple[tuple, tuple]] = field(default_factory=list)
    stops: int = 0
    held: str | None = None
    width: float = OPEN_WIDTH
    off_shelf: list[str] = field(default_factory=list)
    places: int = 0

    def _enter(self, name: str) -> None:
        self.calls.append(name)
        if self.on_call is not None:
            self.on_call(self, name)

    # Cell
    def view(self, row: int) -> float:
        self._enter(f"view {row}")
        return 1.0

    def scan(self, rows: Sequence[int]) -> ShelfScan:
        self._enter(f"scan {list(rows)}")
        return ShelfScan(
            slots=tuple(self.shelf),
            centroids={k: slot_center(k) for k, s in enumerate(self.shelf) if s is not None},
            problems=self.anomalies,
            off_shelf=tuple(self.off_shelf),
        )

    def plan(self, current, target) -> Plan:
        self._enter("plan")
        self.plans.append((tuple(current), tuple(target)))
        return self.plan_reply or greedy_plan(current, target)

    def pick(self, slot: int, centroid, item: str, on_grasp) -> GraspResult:
        self._enter(f"pick {slot}")
        on_grasp()
        if centroid != slot_center(slot) or self.shelf[slot] is None:
            self.width = 0.0
            return GraspResult(width=0.0, holding=False, motion_s=3.5)
        if self.failing_grasps.get(slot, 0) > 0:
            self.failing_grasps[slot] -= 1
            self.width = 0.0
            return GraspResult(width=0.0, holding=False, motion_s=3.5)
        if self.slip_after_lift.get(slot, 0) > 0:  # held when closed, slid back onto its board in the lift
            self.slip_after_lift[slot] -= 1
            self.width = 0.0
            return GraspResult(width=0.0, holding=True, motion_s=3.5)
        self.held, self.shelf[slot] = self.shelf[slot], None
        self.width = THICKNESS
        if self.lose_after_grasp is not None:
            service, self.lose_after_grasp = self.lose_after_grasp, None
            self.lose(service)
        return GraspResult(width=THICKNESS, holding=True, motion_s=3.5)

    def place(self, slot: int, item: str, on_release) -> float:
        self._enter(f"place {slot}")
        if self.held is None:
            raise StepFailed("placing with an empty hand")
        if self.stopped_places.get(self.places) == "refused":
            self.places += 1
            raise StepFailed("motion: arm_error: insert: the arm refused the trajectory", kind="arm_error")
        if self.stopped_places.get(self.places) == "before" or self.shelf[slot] is not None:
            # the held book meets a book in the way (or whatever): the reflex stops the arm, the book still held
            self.places += 1
            raise StepFailed("motion: arm_stopped: stopped by the collision reflex: the held book was pushed", kind="arm_stopped")
        if self.places in self.drops:  # the book slips out on the way
            fell_into = self.drops[self.places]
            if fell_into is None:
                self.off_shelf.append(self.held)
            else:
                self.shelf[fell_into] = self.held
            self.held, self.width = None, 0.0
        else:
            self.shelf[slot], self.held = self.held, None
        on_release()
        self.width = OPEN_WIDTH
        if self.on_place is not None:
            self.on_place(self, self.places)
        self.places += 1
        if self.stopped_places.get(self.places - 1) == "after":  # let go, then the retreat was blocked
            raise StepFailed("retreat: trajectory starts 0.076 rad from the arm's position", kind="arm_error")
        return 3.5

    def gripper_width(self) -> float:
        self._enter("gripper_width")
        return self.width

    def release(self) -> float:
        self._enter("release")
        self.width = OPEN_WIDTH
        return 0.5

    def stop(self) -> None:
        self.stops += 1

    def missing_services(self) -> set[str]:
        return set(self.missing)

    def wait_for_services(self, names: set[str], timeout_s: float, interrupted) -> set[str]:
        self.calls.append(f"wait {sorted(names)}")
        if interrupted():
            return names & self.missing
        if self.comes_back:
            self.missing -= names
        return names & self.missing

    # helpers for tests
    def lose(self, service: str) -> None:
        self.missing.add(service)
        raise DependencyLost({service}, "no reply")

    def motions(self) -> list[str]:
        return [c for c in self.calls if c.split()[0] in ("pick", "place")]
