"""The Franka hand: moves and force-limited grasps with its finger servo, which object it holds, and the
slip fault (pads that lose their grip in the lift or in transfer). A mixin of `Simulator`."""

from __future__ import annotations

import numpy as np

from schemas.arm import GripperGrasp, GripperMove, GripperReply
from services.sim_arm import scene
from sonrt.robot_model import GRIPPER_MAX_FORCE

# The gripper servo lags its ramped target by this much once something blocks the fingers.
GRIPPER_BLOCKED_LAG = 0.002  # m of half-width
# ... and moves at less than this share of the ramp's speed: a finger that lags while still moving is
# only accelerating (a fast ramp outruns the servo in free motion), not blocked.
GRIPPER_STALLED_FRACTION = 0.25
GRIPPER_SQUEEZE_S = 0.15  # time for the grasp force to build up once the fingers are blocked
GRIPPER_MIN_WIDTH_HOLDING = 0.002  # m: fingers closer than this hold nothing
# Once blocked, the hand presses with the grasp force, but like any motor it loses force with speed: the
# fingers close no faster than this when nothing is left between them (a slip), instead of snapping
# shut at metres per second onto whatever they pass. A DC motor's torque-speed line, as finger damping.
GRIPPER_FREE_SPEED = 0.1  # m/s of the width (both fingers together), the Franka hand's top speed
# Slip fault: once the held book is out of its slot (further from where it was grasped than its own
# depth and this margin), the pads lose their grip, as a worn or dusty pad would, and the book slides
# out under its own weight.
SLIP_CLEAR_MARGIN = 0.02  # m
SLIP_LIFT_RISE = 0.004  # m: a "lift" slip lets go this far into the lift, while the book is still in its slot
SLIP_FRICTION = 0.01
# While the pads slip, the squeezed book escapes from between them: the two pads slide off its edge
# microseconds apart, and in one whole step one pad would still press with the full grasp force after
# the other let go (a shove that spins the book over). Finer steps resolve that escape.
SLIP_SUBSTEPS = 10


class Gripper:
    def gripper_width(self) -> float:
        return float(np.sum(self.data.qpos[self._finger_qpos]))

    def held_book(self) -> str | None:
        """The book both fingers touch, if any (the one the hand holds)."""
        left_body, right_body = self._fingers
        touching: dict[int, set[int]] = {left_body: set(), right_body: set()}
        for a, b in self.data.contact.geom[: self.data.ncon]:
            for mine, other in ((a, b), (b, a)):
                body = self.model.geom_bodyid[mine]
                if body in touching:
                    touching[body].add(int(other))
        both = touching[left_body] & touching[right_body]
        return next((self._geom_book[g] for g in both if g in self._geom_book), None)

    def _drive_gripper(self, target: float, speed: float, force: float, squeeze: bool) -> None:
        """Ramp the finger servo to half-width `target` at `speed` (of the width); with `squeeze`,
        press with `force` once something blocks the fingers."""
        self.model.dof_damping[self._finger_qvel] = self._finger_damping
        self.model.actuator_forcerange[self._gripper_act] = (-2 * force, 2 * force)
        dt = self.model.opt.timestep
        rate = speed / 2 * dt  # half-width per step
        setpoint = float(self.data.qpos[self._finger_qpos].mean())
        deadline = self.sim_time + scene.GRIPPER_HALF_STROKE * 2 / speed + 1.0
        while self.sim_time < deadline:
            half = float(self.data.qpos[self._finger_qpos].mean())
            stalled = abs(float(self.data.qvel[self._finger_qvel].mean())) < GRIPPER_STALLED_FRACTION * speed / 2
            if squeeze and setpoint < half - GRIPPER_BLOCKED_LAG and stalled:
                break  # blocked by an object (or by the other finger)
            if abs(setpoint - target) < 1e-9 and abs(float(self.data.qvel[self._finger_qvel].mean())) < 1e-3:
                break
            setpoint = max(target, setpoint - rate) if target < setpoint else min(target, setpoint + rate)
            self.data.ctrl[self._gripper_act] = setpoint
            self.step()
            self._advance_slip()
        if squeeze:
            self.data.ctrl[self._gripper_act] = scene.GRIPPER_CTRL_MIN  # press with the force limit
            self.step(self._steps(GRIPPER_SQUEEZE_S))
            # Holding: each finger is pushed with `force`, so this damping lets it move at most half the free speed.
            self.model.dof_damping[self._finger_qvel] = force / (GRIPPER_FREE_SPEED / 2)

    def gripper_move(self, req: GripperMove) -> GripperReply:
        started = self.sim_time
        self._restore_pads()
        self._slip_book = None
        self._drive_gripper(req.width / 2, req.speed, GRIPPER_MAX_FORCE, squeeze=False)
        return GripperReply(
            width=self.gripper_width(),
            holding=self.held_book() is not None,
            sim_time=self.sim_time,
            duration_s=self.sim_time - started,
        )

    def gripper_grasp(self, req: GripperGrasp) -> GripperReply:
        started = self.sim_time
        self._restore_pads()
        self._slip_book = None
        self._drive_gripper(0.0, req.speed, req.force, squeeze=True)
        width = self.gripper_width()
        book = self.held_book()
        in_band = req.width - req.epsilon_inner <= width <= req.width + req.epsilon_outer
        holding = book is not None and in_band and width > GRIPPER_MIN_WIDTH_HOLDING
        if holding and self._faults.slip_next_grasp:
            self._faults.slip_next_grasp = False
            self._slip_book = (book, self._book_position(book))
        return GripperReply(width=width, holding=holding, sim_time=self.sim_time, duration_s=self.sim_time - started)

    def _advance_slip(self) -> None:
        if self._slip_book is None:
            return
        book, grasped_at = self._slip_book
        moved = self._book_position(book) - grasped_at
        if self._faults.slip_when == "lift":
            slipping = moved[2] > SLIP_LIFT_RISE
        else:
            slipping = np.linalg.norm(moved) > self._books[book].size[1] + SLIP_CLEAR_MARGIN
        if slipping:
            self.model.geom_friction[self._pads, 0] = SLIP_FRICTION
            self._pads_slipping = True
            self._slip_book = None

    def _restore_pads(self) -> None:
        self.model.geom_friction[self._pads] = self._pad_friction
        self._pads_slipping = False
