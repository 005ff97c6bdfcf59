"""The sort's moves: each a verified pick (a failed grasp retried from a fresh look at the slot), a
place (a carry the arm's collision reflex stops goes to another slot believed free), and a look at the
rows the move changed; and the place that a new run of an interrupted job still owes."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from schemas.common import Token
from schemas.executive import MoveRecord
from schemas.sorter import Move, apply_move
from services.executive.cell import GraspResult, Obstacle, PlaceAhead, ShelfScan, StepFailed
from services.executive.checks import grasp_problem, scan_difference, width_problem
from services.executive.job import JobFailed
from services.executive.sort_scan import ShelfJob


@dataclass(frozen=True)
class Rescanned:
    """A pick or place that did not end as planned: the shelf was scanned again, and what differed."""

    scan: ShelfScan
    mismatch: str
    attempts: int = 0


class MovingJob(ShelfJob):
    """A shelf job that moves books: the moves of a plan, verified one by one."""

    def _execute(self, moves: Sequence[Move], scan: ShelfScan) -> tuple[ShelfScan, str | None]:
        """Do the moves, verifying each; returns the last scan and what differed from the expectation.
        A move counts as done when the scan after it shows the book in its destination."""
        expected = scan.slots
        for index, move in enumerate(moves):
            started, motion_before = self._clock(), self.record.robot_motion_s
            scan, mismatch, attempts = self._do_move(move, scan, last=index == len(moves) - 1)
            if mismatch is not None:
                return self._seen_whole(scan), mismatch
            if scan.slots[move.dst] == move.item:
                self._record_move(move, attempts, self.record.robot_motion_s - motion_before, self._clock() - started)
            expected = apply_move(expected, move)
            mismatch = scan_difference(scan, expected)
            if mismatch is not None:
                return self._seen_whole(scan), f"after moving {move.item} {move.src}->{move.dst}: {mismatch}"
        return scan, None

    def _record_move(self, move: Move, attempts: int, motion_s: float, wall_s: float) -> None:
        done = MoveRecord(
            index=self.record.moves_done,
            item=move.item,
            src=move.src,
            dst=move.dst,
            grasp_attempts=attempts,
            robot_motion_s=motion_s,
            wall_s=wall_s,
        )
        self.record.moves.append(done)
        self.record.moves_done += 1
        self.machine.record_move(done)

    def _do_move(self, move: Move, scan: ShelfScan, last: bool) -> tuple[ShelfScan, str | None, int]:
        """A verified pick, a place (re-routed when the carry is stopped), and a look at the shelf after
        (every row after the `last` move of a plan)."""
        n = f"move {self.record.moves_done + 1}/{self.record.moves_planned}"
        thicknesses = self.thicknesses.get(move.item, self.all_thicknesses)
        self.record.move_in_progress = move  # an executive restarted while the hand holds the book finishes it
        picked = self._verified_pick(move, scan, n, thicknesses)
        if isinstance(picked, Rescanned):
            self.record.move_in_progress = None
            return picked.scan, picked.mismatch, picked.attempts
        book, attempts = picked
        placed = self._rerouted_place(move, book, scan.slots, n, thicknesses)
        self.record.move_in_progress = None
        if isinstance(placed, Rescanned):
            return placed.scan, placed.mismatch, attempts
        self.books.placed(
            placed, Obstacle(self.shelf.book_center(placed, book.size[2]), book.size)
        )  # until a scan shows it
        changed = [placed // self.slots_per_row, move.src // self.slots_per_row]  # the arm is at the destination
        whole = last or self.policy.post_place_look == "all_rows"
        rows = list(dict.fromkeys([*changed, *self.rows] if whole else changed))
        where = "the shelf" if whole else f"row{'s' if len(rows) > 1 else ''} {', '.join(map(str, rows))}"
        return (
            self._scan("verifying_place", f"looking at {where} after placing {move.item} in slot {placed}", rows),
            None,
            attempts,
        )

    def _verified_pick(
        self, move: Move, scan: ShelfScan, n: str, thicknesses: Sequence[float]
    ) -> tuple[Obstacle, int] | Rescanned:
        """Pick until the gripper width after the lift shows the book held (the book and the attempts it
        took), retrying a failed grasp from a fresh look at the slot, a bounded number of times; or the
        shelf scanned again when the slot no longer shows the book."""
        book = Obstacle(scan.centroids[move.src], scan.sizes[move.src])
        attempts = 0
        while True:
            attempts += 1
            self.machine.go("moving_to_pick", f"{n}: to {move.item} in slot {move.src}")
            closing = self._on_stage("moving_to_pick", "grasping", f"{n}: closing the gripper on {move.item}")
            # The place planned while the pick runs: into move.dst, the picked book in the hand (_place_in).
            ahead = (
                PlaceAhead(move.dst, book.size, tuple(self._obstacles(move.src, move.dst)), self._view_after(move.dst))
                if self.policy.plan_ahead
                else None
            )
            grasp = self._attempt(
                "moving_to_pick",
                lambda: self.cell.pick(move.src, book, move.item, self._obstacles(move.src), closing, ahead),
                on_resume=lambda: self._grasp_in_hand(thicknesses),
            )
            closing()  # when the hand's report of the closing was not seen during the motion
            self.record.robot_motion_s += grasp.motion_s
            self.machine.go(
                "verifying_grasp", f"gripper at {grasp.width * 1000:.1f} mm after the lift, holding={grasp.holding}"
            )
            problem = grasp_problem(grasp, thicknesses, self.policy.width_tolerance_m)
            if problem is None:
                self.books.picked(move.src)  # in the hand now: not an obstacle where it stood
                return book, attempts
            self._motion("verifying_grasp", "", self.cell.release)
            if attempts >= self.policy.max_grasp_attempts:
                raise JobFailed(f"could not grasp {move.item} in slot {move.src} in {attempts} attempts: {problem}")
            self.record.grasp_retries += 1
            look = self._look_at(move.src, f"grasp {attempts} failed ({problem}); looking at slot {move.src} again")
            if look.slots[move.src] != move.item or move.src not in look.centroids:
                full = self._scan("scanning", f"slot {move.src} no longer shows {move.item}; scanning the shelf")
                return Rescanned(
                    full, f"slot {move.src} showed {look.slots[move.src] or 'nothing'} after a failed grasp", attempts
                )
            book = Obstacle(look.centroids[move.src], look.sizes[move.src])

    def _rerouted_place(
        self, move: Move, book: Obstacle, before: Sequence[Token], n: str, thicknesses: Sequence[float]
    ) -> int | Rescanned:
        """Carry the held book to its slot and set it down; the slot it ended in. A carry the collision reflex
        stops (the slot was taken since the last scan) goes to another slot believed free, a bounded number
        of times; a place stopped after the release, or a book lost when stopped, is for the camera to see."""
        believed = list(before)
        believed[move.src] = None  # the book is in the hand
        blocked: list[int] = []
        dst = move.dst
        self.machine.go("moving_to_place", f"{n}: carrying {move.item} to slot {dst}")
        while True:
            try:
                return self._place_in(move, book, dst, n, thicknesses)
            except JobFailed as failed:
                step = failed.__cause__
                if not isinstance(step, StepFailed) or step.kind not in ("arm_error", "arm_stopped"):
                    raise
                if self.machine.phase == "placing":
                    # The hand let go and then the arm was stopped (something in the way of the retreat):
                    # where the books are is for the camera to say, and the re-plan.
                    self._stale_rows = set(self.rows)
                    scan = self._scan(
                        "verifying_place", f"the place in slot {dst} was stopped ({step}); looking at the shelf"
                    )
                    return Rescanned(scan, f"the place of {move.item} in slot {dst} was stopped: {step}")
                if step.kind != "arm_stopped":
                    raise
            # The reflex stopped the carry or the insertion: something is in slot `dst` (a book a person put
            # there since the last scan, say). The camera cannot tell what while the hand holds a book (the
            # book fills its view), so the book goes to another slot believed free; the scan after the place
            # then shows the shelf and the job re-plans from it.
            lost = width_problem(self.cell.gripper_width(), thicknesses, self.policy.width_tolerance_m)
            if lost is not None:
                scan = self._scan(
                    "scanning", f"the carry to slot {dst} was stopped ({step}) and {lost}; looking at the shelf"
                )
                return Rescanned(scan, f"{move.item} was lost when the carry to slot {dst} was stopped: {step}")
            blocked.append(dst)
            if len(blocked) >= self.policy.max_place_attempts:
                raise JobFailed(
                    f"could not place {move.item}: stopped at slots {', '.join(map(str, blocked))}; last: {step}"
                )
            self.record.place_retries += 1
            stopped_at, dst = dst, self._another_destination(move, believed, blocked)
            self.machine.go(
                "moving_to_place",
                f"{n}: the carry to slot {stopped_at} was stopped ({step}); backing out and placing {move.item} in slot {dst}",
            )

    def _place_in(self, move: Move, book: Obstacle, dst: int, n: str, thicknesses: Sequence[float]) -> int:
        """Carry the held book to slot `dst` and set it down there; `dst`."""
        opening = self._on_stage("moving_to_place", "placing", f"{n}: releasing {move.item} in slot {dst}")
        then_view = self._view_after(dst)
        self._motion(
            "moving_to_place",
            "",
            lambda: self.cell.place(dst, move.item, book.size, self._obstacles(dst), opening, then_view),
            on_resume=lambda: self._place_left(thicknesses),
        )
        opening()  # when the hand's report of the opening was not seen during the motion
        self._stale_rows = set(self.rows)
        return dst

    def _view_after(self, dst: int) -> int:
        """The look after a place starts at the destination's row: the place goes on to its view pose."""
        return dst // self.slots_per_row

    def _another_destination(self, move: Move, believed: Sequence[Token], blocked: Sequence[int]) -> int:
        """A slot for the held book other than the `blocked` ones: of those the last scan showed free (and
        the book's own), the one from which the sorter needs the fewest moves."""
        candidates = [k for k, token in enumerate(believed) if token is None and k not in blocked]
        if not candidates:
            raise JobFailed(
                f"slot(s) {', '.join(map(str, blocked))} are blocked and no other slot is free for {move.item}"
            )

        def moves_left(slot: int) -> int:
            after = list(believed)
            after[slot] = move.item
            plan = self._attempt("moving_to_place", lambda: self.cell.plan(after, self.record.target))
            return len(plan.moves) if plan.feasible else len(believed) * len(believed)

        return min(candidates, key=lambda k: (moves_left(k), k != move.src))

    def _on_stage(self, during: str, stage: str, reason: str) -> Callable[[], None]:
        """A callback that moves the machine to `stage` once, if it is still in `during`."""
        return lambda: self.machine.go_if(during, stage, reason)

    def _grasp_in_hand(self, thicknesses: Sequence[float]) -> GraspResult | None:
        """After a pause during a pick: the grasp, if the hand already holds the book; None to pick again."""
        width = self.cell.gripper_width()
        if width_problem(width, thicknesses, self.policy.width_tolerance_m) is None:
            return GraspResult(width=width, holding=True, motion_s=0.0)
        return None

    def _place_left(self, thicknesses: Sequence[float]) -> float | None:
        """After a pause during a place: done (the verification scan will tell where the book is) once
        the hand is no longer holding it; None to place again."""
        if width_problem(self.cell.gripper_width(), thicknesses, self.policy.width_tolerance_m) is None:
            return None
        return 0.0

    def _finish_interrupted_move(self) -> ShelfScan | None:
        """A new run of an interrupted job: if the hand still holds a book (the executive stopped between
        a pick and its place), the place goes on into the move's slot, among the books last seen, and the
        shelf is looked at; None when the hand is empty (the run starts from a scan)."""
        run = f"run {self.record.resumed_runs + 1} of the job (the executive had stopped)"
        self.machine.go("verifying_grasp", f"{run}: does the hand still hold a book?")
        thicknesses = self.all_thicknesses
        width = self._attempt("verifying_grasp", self.cell.gripper_width)
        if width_problem(width, thicknesses, self.policy.width_tolerance_m) is not None:
            return None  # the hand is empty: the scan says where everything is
        move = self.record.move_in_progress
        if move is None:
            raise JobFailed(
                "the gripper holds a book and the interrupted run recorded no move in progress: take it out of the hand"
            )
        believed = list(self.record.final_shelf or [None] * self.shelf.num_slots)
        believed[move.src] = None
        for k, token in enumerate(believed):
            if token is not None:
                size = self._size_of.get(token, self._largest)
                self.books.placed(k, Obstacle(self.shelf.book_center(k, size[2]), size))
        size = self._size_of.get(move.item, self._largest)
        book = Obstacle(self.shelf.book_center(move.src, size[2]), size)
        n = f"{run}: the interrupted move of {move.item} {move.src}->{move.dst}"
        placed = self._rerouted_place(move, book, believed, n, self.thicknesses.get(move.item, thicknesses))
        self.record.move_in_progress = None
        if isinstance(placed, Rescanned):
            return placed.scan
        return self._scan("verifying_place", f"{n}: set down in slot {placed}; looking at the shelf")
