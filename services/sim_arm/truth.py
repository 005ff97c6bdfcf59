"""What the simulator knows and no robot service may: where every book really is (truth), a person
moving a book (disturb), and the faults tests and evaluations inject. A mixin of `Simulator`."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np
import pinocchio as pin

from schemas.arm import Contact
from schemas.common import Pose, Token
from schemas.sim import BookTruth, FaultReply, SimFault, SimTruth
from services.sim_arm.errors import SimError, SlotBlocked
from sonrt import charuco
from sonrt.transforms import as_pose

RESET_SETTLE_S = 0.3  # books set a hair above their board (a reset, a person) drop onto it
# A book is "in a slot" when its center is within these bounds of the slot's standing pose.
SLOT_TOLERANCE_XY = 0.04  # m
SLOT_TOLERANCE_Z = 0.008  # m
UPRIGHT_COS = math.cos(math.radians(10))
UPRIGHT = (1.0, 0.0, 0.0, 0.0)  # a book's orientation standing in a slot (quaternion w, x, y, z)
LYING = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)  # on its side: its height along the row
PERSON_SHELF_XY = (-0.8, -1.0)  # m: where a person leaves the books taken away (behind the robot, out of view)


@dataclass
class _Faults:
    """The faults in force, named as `SimFault` names them (what is not in a request stays as it is)."""

    slip_next_grasp: bool = False
    slip_when: str = "transfer"
    camera_mount_offset_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera_mount_offset_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera_principal_offset_px: tuple[float, float] = (0.0, 0.0)
    camera_focal_scale: float = 1.0
    depth_noise: float = 0.0  # on top of the settings' noise
    lose_frames: int = 0
    noise_burst_frames: int = 0
    noise_burst_depth: float = 0.05


@dataclass
class MotionRecord:
    """What the arm's trajectories did since the last reset, for tests and benchmarks: the servos' worst
    tracking error, and every part of the arm that touched something other than the book it held."""

    max_tracking_error: float = 0.0
    contacts: set[str] = field(default_factory=set)

    def add(self, tracking_error: float, contacts: list[Contact]) -> None:
        self.max_tracking_error = max(self.max_tracking_error, tracking_error)
        self.contacts.update(f"{c.robot_part}-{c.other}" for c in contacts)


def own_books(sim) -> set[str]:
    """The ids of the cell's own books (not the strangers a person may bring)."""
    return {b.id for b in sim.cell.books}


class Truth:
    def _book_position(self, book_id: str) -> np.ndarray:
        return self.data.xpos[self._book_body[book_id]].copy()

    def _book_upright(self, book_id: str) -> bool:
        """Standing: its height axis vertical, on either end (a box has no top; a hand turned over
        about its approach axis while carrying sets the book down on its other end)."""
        return bool(abs(self.data.xmat[self._book_body[book_id]][8]) >= UPRIGHT_COS)

    def book_slot(self, book_id: str) -> int | None:
        """The slot `book_id` stands upright in, or None."""
        if not self._book_upright(book_id):
            return None
        pos = self._book_position(book_id)
        tolerance = np.array([SLOT_TOLERANCE_XY, SLOT_TOLERANCE_XY, SLOT_TOLERANCE_Z])
        for slot in range(self.cell.shelf.num_slots):
            if np.all(np.abs(pos - self.slot_pose(slot, book_id)) < tolerance):
                return slot
        return None

    def _slot_occupant(self, slot: int, besides: str | None = None) -> str | None:
        """Any book in play (other than `besides`) near `slot`'s standing pose, upright or not."""
        shelf = self.cell.shelf
        x, y, board = shelf.slot_floor(slot)
        for bid in self._in_play:
            if bid == besides:
                continue
            pos = self._book_position(bid)
            on_row = board - 0.01 < pos[2] < board + shelf.inner_height
            if on_row and abs(pos[1] - y) < shelf.slot_pitch / 2 and abs(pos[0] - x) < shelf.inner_depth:
                return bid
        return None

    def truth(self) -> SimTruth:
        layout: list[Token] = [None] * self.cell.shelf.num_slots
        books = []
        held = self.held_book()
        for bid in self._in_play:
            slot = self.book_slot(bid)
            if slot is not None:
                layout[slot] = self._books[bid].cls
            books.append(
                BookTruth(
                    id=bid,
                    color=self._books[bid].cls,
                    position=tuple(float(v) for v in self._book_position(bid)),
                    slot=slot,
                    upright=self._book_upright(bid),
                    held=bid == held,
                )
            )
        return SimTruth(
            layout=layout,
            books=books,
            sim_time=self.sim_time,
            camera_mount=as_pose(self._camera_mount),
            calibration_board=self._board_truth(),
            arm_contacts=sorted(self._motions.contacts),
            max_tracking_error=self._motions.max_tracking_error,
        )

    def _board_truth(self) -> Pose | None:
        """The board frame where the plate really is (the scene prints it with its y against the plate's)."""
        if self._board_body is None:
            return None
        board = self.cell.calibration_board
        plate = pin.SE3(
            self.data.xmat[self._board_body].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0]),
            self.data.xpos[self._board_body].copy(),
        )
        return as_pose(plate * charuco.plate_center(board).actInv(charuco.board_origin(board)))

    def disturb(self, src: int | None, dst: int | None, action: str = "move", cls: str | None = None) -> list[Token]:
        """A person's act at the shelf (`SimDisturb` says which); returns the layout after it."""
        n = self.cell.shelf.num_slots
        for name, slot in (("src", src), ("dst", dst)):
            if slot is not None and not 0 <= slot < n:
                raise SimError(f"{name} slot {slot} is outside 0..{n - 1}")
        if action == "move" and src == dst:
            raise SimError("src and dst are the same slot")
        if action == "return":
            book = self._book_in_no_slot(cls)
        elif action == "add":
            book = next(
                (
                    b
                    for b in self._books
                    if b not in self._in_play and b not in own_books(self) and self._books[b].cls == cls
                ),
                None,
            )
            if book is None:
                raise SimError(f"no book of class {cls!r} the cell does not own is left to bring")
        else:
            book = next((bid for bid in self._in_play if self.book_slot(bid) == src), None)
            if book is None:
                raise SimError(f"slot {src} holds no upright book")
            if book == self.held_book():
                raise SimError(f"the book in slot {src} is in the gripper")
        if action in ("move", "return", "add"):
            occupant = self._slot_occupant(dst, besides=book)  # a book knocked over is set upright where it lies
            if occupant is not None and occupant == self.held_book():  # possible once the hand has left
                raise SlotBlocked(f"slot {dst} is blocked by the robot (the book in its hand, {occupant})")
            if occupant is not None:
                raise SimError(f"slot {dst} is occupied by {occupant}")
            self._person_sets(book, self._standing_pose(book, dst), f"slot {dst}")
            if book not in self._in_play:
                self._in_play.append(book)
        elif action == "take":
            x, y = PERSON_SHELF_XY
            taken = sum(1 for b in self._in_play if self._book_position(b)[0] < x + 0.2)
            self._person_sets(book, ((x, y + 0.1 * taken, self._books[book].size[2] / 2 + 1e-3), UPRIGHT), "the floor")
        else:  # knock: over onto its side in its slot, its height along the row, its thickness up
            x, y, _ = self.slot_pose(src, book)
            board = self.cell.shelf.slot_floor(src)[2]
            self._person_sets(book, ((x, y, board + self._books[book].size[0] / 2 + 5e-4), LYING), f"slot {src}")
        return self.truth().layout

    def _book_in_no_slot(self, cls: str | None) -> str:
        held = self.held_book()
        for bid in self._in_play:
            if bid != held and self.book_slot(bid) is None and cls in (None, self._books[bid].cls):
                return bid
        raise SimError(f"no {cls + ' ' if cls else ''}book is out of its slots (and out of the hand)")

    def _standing_pose(self, book_id: str, slot: int) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        x, y, z = self.slot_pose(slot, book_id)
        return (x, y, z + 5e-4), UPRIGHT

    def _person_sets(self, book: str, pose: tuple[tuple[float, float, float], tuple[float, ...]], where: str) -> None:
        """Put `book` at `pose` (position, quaternion) and let it settle, unless the robot is in the way:
        a person cannot put a book where the hand (or the book it holds) is; it is put back untouched."""
        adr = self._book_qpos[book]
        before = self.data.qpos[adr : adr + 7].copy()
        self._set_book_pose(book, pose[0], pose[1])
        mujoco.mj_forward(self.model, self.data)
        # robot parts and other books where the book now is (a board or a wall does not count)
        in_the_way = [
            self._geom_label(g)
            for g in self._touching(self._book_geom[book])
            if self._robot_geom[g] or g in self._geom_book
        ]
        if in_the_way:
            self.data.qpos[adr : adr + 7] = before
            mujoco.mj_forward(self.model, self.data)
            raise SlotBlocked(f"{where} is blocked by the robot ({', '.join(dict.fromkeys(in_the_way))})")
        self.step(self._steps(RESET_SETTLE_S))

    def inject_fault(self, fault: SimFault) -> None:
        for name, value in fault.model_dump(exclude_none=True).items():
            setattr(self._faults, name, value)
        self._apply_camera_faults()

    def faults(self) -> FaultReply:
        return FaultReply(**asdict(self._faults))
