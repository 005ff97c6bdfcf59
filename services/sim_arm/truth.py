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


@dataclass
class MotionRecord:
    """What the arm's trajectories did since the last reset, for tests and benchmarks: the servos' worst
    tracking error, and every part of the arm that touched something other than the book it held."""

    max_tracking_error: float = 0.0
    contacts: set[str] = field(default_factory=set)

    def add(self, tracking_error: float, contacts: list[Contact]) -> None:
        self.max_tracking_error = max(self.max_tracking_error, tracking_error)
        self.contacts.update(f"{c.robot_part}-{c.other}" for c in contacts)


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

    def _slot_occupant(self, slot: int) -> str | None:
        """Any book in play near `slot`'s standing pose, upright or not."""
        shelf = self.cell.shelf
        x, y, board = shelf.slot_floor(slot)
        for bid in self._in_play:
            pos = self._book_position(bid)
            on_row = board - 0.01 < pos[2] < board + shelf.inner_height
            if on_row and abs(pos[1] - y) < shelf.slot_pitch / 2 and abs(pos[0] - x) < shelf.inner_depth:
                return bid
        return None

    def truth(self) -> SimTruth:
        layout: list[Token] = [None] * self.cell.shelf.num_slots
        books = []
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
        plate = pin.SE3(self.data.xmat[self._board_body].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0]), self.data.xpos[self._board_body].copy())
        return as_pose(plate * charuco.plate_center(board).actInv(charuco.board_origin(board)))

    def disturb(self, src: int, dst: int) -> list[Token]:
        n = self.cell.shelf.num_slots
        for name, slot in (("src", src), ("dst", dst)):
            if not 0 <= slot < n:
                raise SimError(f"{name} slot {slot} is outside 0..{n - 1}")
        if src == dst:
            raise SimError("src and dst are the same slot")
        book = next((bid for bid in self._in_play if self.book_slot(bid) == src), None)
        if book is None:
            raise SimError(f"slot {src} holds no upright book")
        if book == self.held_book():
            raise SimError(f"the book in slot {src} is in the gripper")
        occupant = self._slot_occupant(dst)
        if occupant is not None:
            raise SimError(f"slot {dst} is occupied by {occupant}")
        adr = self._book_qpos[book]
        before = self.data.qpos[adr : adr + 7].copy()
        self._place_book(book, dst)
        mujoco.mj_forward(self.model, self.data)
        # robot parts and other books where the book now is (a board or a wall does not count)
        in_the_way = [
            self._geom_label(g) for g in self._touching(self._book_geom[book]) if self._robot_geom[g] or g in self._geom_book
        ]
        if in_the_way:
            # A person cannot put a book where the hand (or the book it holds) is: put it back untouched.
            self.data.qpos[adr : adr + 7] = before
            mujoco.mj_forward(self.model, self.data)
            raise SlotBlocked(f"slot {dst} is blocked by the robot ({', '.join(dict.fromkeys(in_the_way))})")
        self.step(self._steps(RESET_SETTLE_S))
        return self.truth().layout

    def inject_fault(self, fault: SimFault) -> None:
        for name, value in fault.model_dump(exclude_none=True).items():
            setattr(self._faults, name, value)
        self._apply_camera_faults()

    def faults(self) -> FaultReply:
        return FaultReply(**asdict(self._faults))
