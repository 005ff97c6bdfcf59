"""The simulated cell: a pure class (no Zenoh) that offers what a Panda driver offers, plus sim-only truth.

Physics is MuJoCo contact dynamics throughout: a book moves only because fingers squeeze it, the shelf
carries it or gravity pulls it. One thread must own an instance (MuJoCo data is not thread-safe).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np
import pinocchio as pin

from schemas.arm import (
    ArmState,
    CameraFrame,
    CameraIntrinsics,
    CaptureRequest,
    Contact,
    ExecuteReply,
    GripperGrasp,
    GripperMove,
    GripperReply,
    JointTrajectory,
)
from schemas.common import Pose, Token
from schemas.config import CellConfig
from schemas.settings import SimSettings
from schemas.sim import BookTruth, FaultReply, SimFault, SimTruth
from services.sim_arm import scene
from sonrt.config import load_cell_config
from sonrt.robot_model import ARM_JOINTS, FINGER_JOINTS, GRIPPER_MAX_FORCE, Q_MAX, Q_MIN, V_MAX
from sonrt import charuco
from sonrt.transforms import as_pose, rpy_matrix

# A trajectory whose first sample is at t=0 must start where the arm is.
START_TOLERANCE = 0.05  # rad
LIMIT_TOLERANCE = 1e-6  # rad, for limits met exactly by a planner
VELOCITY_TOLERANCE = 1.01  # relative: rounding of a planner that samples at its velocity limit
SETTLE_MAX_S = 0.5  # after the last sample the servos get this long to come to rest
SETTLE_SPEED = 0.01  # rad/s, "at rest"
# The collision reflex: the arm stops where it is once a joint lags its command by this much, as a
# Panda stops when the external torque passes its threshold (the stiff servos' lag is that torque).
# Free motion, carrying a book included, lags at most 0.003 rad; a held book pushing into another
# lags 0.07-0.26 rad before it would have reached its goal.
REFLEX_TRACKING_ERROR = 0.02  # rad
REFLEX_HOLD_S = 0.2  # the arm holds still this long after a reflex stop before it reports
# A held book is carried clear of everything, so a sideways push on it (a Panda's Cartesian collision
# threshold on the hand) means it has met something: stop before shoving it along. Below a standing
# book's sliding friction on its board (0.6 * 0.35 kg * g = 2 N); the board's support at the start of
# a lift pushes up, not sideways, and does not count.
REFLEX_HELD_PUSH_N = 1.0
RESET_SETTLE_S = 0.3  # books placed a hair above their board drop onto it
# The gripper servo lags its ramped target by this much once something blocks the fingers.
GRIPPER_BLOCKED_LAG = 0.002  # m of half-width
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
# A book is "in a slot" when its center is within these bounds of the slot's standing pose.
SLOT_TOLERANCE_XY = 0.04  # m
SLOT_TOLERANCE_Z = 0.008  # m
UPRIGHT_COS = math.cos(math.radians(10))
PARK_X = -0.8  # m: books not in the layout wait on the floor behind the robot, out of every view


class SimError(ValueError):
    """A request the simulator refuses (bad input or impossible now); the message says why."""


class SlotBlocked(SimError):
    """A person's move the robot is in the way of: possible once the hand has left."""


@dataclass
class _Faults:
    slip_next_grasp: bool = False
    slip_when: str = "transfer"
    camera_offset_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera_offset_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    principal_offset_px: tuple[float, float] = (0.0, 0.0)
    focal_scale: float = 1.0
    extra_depth_noise: float = 0.0


class Simulator:
    def __init__(self, cell: CellConfig | None = None, settings: SimSettings | None = None):
        self.cell = cell or load_cell_config()
        self.settings = settings or SimSettings()  # the realistic camera; tests that need exact images ask for SimSettings.ideal()
        self.model = scene.build_scene(self.cell, self.settings.timestep).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        name = mujoco.mjtObj
        self._arm_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS])
        self._arm_qvel = np.array([m.jnt_dofadr[m.joint(j).id] for j in ARM_JOINTS])
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in FINGER_JOINTS])
        self._finger_qvel = np.array([m.jnt_dofadr[m.joint(j).id] for j in FINGER_JOINTS])
        self._arm_act = np.array([m.actuator(scene.arm_actuator(j)).id for j in ARM_JOINTS])
        # Velocity feed-forward: a target kv/kp * dq ahead makes the PD servo track a moving setpoint.
        self._feedforward = -m.actuator_biasprm[self._arm_act, 2] / m.actuator_gainprm[self._arm_act, 0]
        self._gripper_act = m.actuator(scene.GRIPPER_ACTUATOR).id
        self._finger_damping = m.dof_damping[self._finger_qvel].copy()
        self._pads = np.array([m.geom(p).id for p in scene.PADS])
        self._fingers = tuple(m.body(f).id for f in ("panda_leftfinger", "panda_rightfinger"))
        self._pad_friction = m.geom_friction[self._pads].copy()
        self._camera = m.camera(scene.CAMERA).id
        self._nominal_intrinsic = m.cam_intrinsic[self._camera].copy()
        self._lights = np.array([m.light(n).id for n in scene.LIGHTS])
        self._light_diffuse = m.light_diffuse[self._lights].copy()

        robot_bodies = {i for i in range(m.nbody) if mujoco.mj_id2name(m, name.mjOBJ_BODY, i).startswith("panda_")}
        self._robot_geom = np.array([m.geom_bodyid[g] in robot_bodies for g in range(m.ngeom)])
        shelf_body = m.body(scene.SHELF_BODY).id
        shelf_geom = m.geom_bodyid == shelf_body
        book_geom = np.isin(m.geom_bodyid, [m.body(scene.book_body(b.id)).id for b in self.cell.books])
        self._board_body = m.body(scene.CALIBRATION_BOARD).id if self.cell.calibration_board is not None else None
        board_geom = m.geom_bodyid == self._board_body
        obstacle = shelf_geom | book_geom | board_geom
        # Contacts an execution reports: a robot geom against the shelf or a book, either way round.
        self._reportable = np.outer(self._robot_geom, obstacle) | np.outer(obstacle, self._robot_geom)
        self._geom_names = [mujoco.mj_id2name(m, name.mjOBJ_GEOM, g) for g in range(m.ngeom)]
        self._body_names = [mujoco.mj_id2name(m, name.mjOBJ_BODY, b) for b in range(m.nbody)]

        self._books = {b.id: b for b in self.cell.books}
        self._book_body = {b.id: m.body(scene.book_body(b.id)).id for b in self.cell.books}
        self._book_geom = {b.id: m.geom(scene.book_body(b.id)).id for b in self.cell.books}
        self._geom_book = {g: bid for bid, g in self._book_geom.items()}
        self._book_qpos = {b.id: m.jnt_qposadr[m.joint(f"{scene.book_body(b.id)}_free").id] for b in self.cell.books}
        self._book_qvel = {b.id: m.jnt_dofadr[m.joint(f"{scene.book_body(b.id)}_free").id] for b in self.cell.books}

        self._in_play: list[str] = []
        self._faults = _Faults()
        self._slip_book: tuple[str, np.ndarray] | None = None  # (book id, position at the grasp)
        self._pads_slipping = False
        self._wrench = np.zeros(6)  # scratch for mj_contactForce
        # Set from any thread (a stop request arrives while the physics thread runs a trajectory).
        self._stop_requested: str | None = None
        self._executing = False
        self._renderer: mujoco.Renderer | None = None
        self._frame_id = 0
        self._noise_rng = np.random.default_rng(self.settings.noise_seed)
        self._listeners: list[tuple[float, Callable[[], None]]] = []
        self._next_notify: list[float] = []
        self._wall_anchor: tuple[float, float] | None = None
        self.reset(seed=0)

    # stepping
    @property
    def sim_time(self) -> float:
        return float(self.data.time)

    def add_step_listener(self, callback: Callable[[], None], period_s: float) -> Callable[[], None]:
        """Call `callback` from the physics loop every `period_s` of sim time (e.g. to publish state);
        returns what removes it."""
        entry = (period_s, callback)
        self._listeners.append(entry)
        self._next_notify.append(self.sim_time)

        def remove() -> None:
            i = self._listeners.index(entry)
            del self._listeners[i], self._next_notify[i]

        return remove

    def step(self, n: int = 1) -> None:
        """Advance physics `n` steps; paced to the wall clock when settings.realtime."""
        half_step = self.model.opt.timestep / 2  # sim time accumulates rounding: compare with slack
        for _ in range(n):
            self._mj_step()
            for i, (period, callback) in enumerate(self._listeners):
                if self.data.time >= self._next_notify[i] - half_step:
                    # On a fixed grid, so the period does not stretch by a step each time.
                    self._next_notify[i] = max(self._next_notify[i] + period, self.data.time + half_step)
                    callback()
            if self.settings.realtime:
                self._pace()

    def _mj_step(self) -> None:
        if self._pads_slipping and self.gripper_width() < GRIPPER_MIN_WIDTH_HOLDING:
            self._pads_slipping = False  # the fingers have closed: nothing is left between them
        if not self._pads_slipping:
            mujoco.mj_step(self.model, self.data)
            return
        dt = self.model.opt.timestep
        self.model.opt.timestep = dt / SLIP_SUBSTEPS
        try:
            for _ in range(SLIP_SUBSTEPS):
                mujoco.mj_step(self.model, self.data)
        finally:
            self.model.opt.timestep = dt

    def _pace(self) -> None:
        now = time.monotonic()
        if self._wall_anchor is None or now - (self._wall_anchor[0] + self.data.time - self._wall_anchor[1]) > 0.1:
            self._wall_anchor = (now, self.data.time)  # fell behind (or first step): re-anchor, no catch-up burst
        ahead = self._wall_anchor[0] + (self.data.time - self._wall_anchor[1]) - now
        if ahead > 0:
            time.sleep(ahead)

    def _steps(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.model.opt.timestep)))

    def idle(self, seconds: float) -> None:
        """Let time pass with the arm holding still (between requests)."""
        self._advance_slip()
        self.step(self._steps(seconds))

    # reset and layouts
    def reset(self, layout: list[Token] | None = None, seed: int | None = None) -> list[Token]:
        """Arm to home, gripper open, books upright in their slots; returns the layout."""
        if layout is not None and seed is not None:
            raise SimError("give a layout or a seed, not both")
        assignment = self._assign(layout) if layout is not None else self._random_assignment(seed or 0)
        t = self.data.time
        mujoco.mj_resetData(self.model, self.data)
        self.data.time = t  # sim time never runs backwards: subscribers order messages by it
        self._restore_pads()
        self.model.dof_damping[self._finger_qvel] = self._finger_damping
        self._slip_book = None
        home = np.array(self.cell.poses.home)
        self.data.qpos[self._arm_qpos] = home
        self.data.ctrl[self._arm_act] = home
        self.data.qpos[self._finger_qpos] = scene.GRIPPER_HALF_STROKE
        self.data.ctrl[self._gripper_act] = scene.GRIPPER_HALF_STROKE
        self._in_play = [bid for bid in assignment if bid is not None]
        parked = [b.id for b in self.cell.books if b.id not in self._in_play]
        for slot, bid in enumerate(assignment):
            if bid is not None:
                self._place_book(bid, slot)
        for i, bid in enumerate(parked):
            self._set_book_pose(bid, (PARK_X, 0.3 * i - 0.3 * len(parked) / 2, self._books[bid].size[2] / 2 + 1e-3))
        self._vary_lighting(seed)
        mujoco.mj_forward(self.model, self.data)
        self.step(self._steps(RESET_SETTLE_S))
        return self.truth().layout

    def _assign(self, layout: list[Token]) -> list[str | None]:
        n = self.cell.shelf.num_slots
        if len(layout) != n:
            raise SimError(f"a layout has {n} slots, got {len(layout)}")
        free = [b.id for b in self.cell.books]
        assignment: list[str | None] = []
        for slot, token in enumerate(layout):
            if token is None:
                assignment.append(None)
                continue
            if token not in self.cell.classes:
                raise SimError(f"slot {slot}: unknown class {token!r}, known {sorted(self.cell.classes)}")
            match = next((bid for bid in free if self._books[bid].cls == token), None)
            if match is None:
                raise SimError(f"slot {slot}: the cell has no more books of class {token!r}")
            free.remove(match)
            assignment.append(match)
        return assignment

    def _random_assignment(self, seed: int) -> list[str | None]:
        rng = np.random.default_rng(seed)
        n = self.cell.shelf.num_slots
        books = [b.id for b in self.cell.books][:n]
        slots = rng.permutation(n)[: len(books)]
        assignment: list[str | None] = [None] * n
        for bid, slot in zip(books, slots):
            assignment[int(slot)] = bid
        return assignment

    def slot_pose(self, slot: int, book_id: str) -> tuple[float, float, float]:
        """Where the center of `book_id` is when it stands in `slot`."""
        return self.cell.shelf.book_center(slot, self._books[book_id].size[2])

    def _place_book(self, book_id: str, slot: int) -> None:
        x, y, z = self.slot_pose(slot, book_id)
        self._set_book_pose(book_id, (x, y, z + 5e-4))

    def _set_book_pose(self, book_id: str, position: tuple[float, float, float]) -> None:
        adr, vadr = self._book_qpos[book_id], self._book_qvel[book_id]
        self.data.qpos[adr : adr + 3] = position
        self.data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[vadr : vadr + 6] = 0.0

    def _vary_lighting(self, seed: int | None) -> None:
        amount = self.settings.lighting_variation
        if amount <= 0:
            return
        # A seeded reset lights the scene the same way every time; otherwise the noise stream decides.
        rng = self._noise_rng if seed is None else np.random.default_rng(seed + 1_000_003)
        scale = 1.0 + amount * rng.uniform(-1.0, 1.0, size=(len(self._lights), 1))
        self.model.light_diffuse[self._lights] = np.clip(self._light_diffuse * scale, 0.0, 1.0)

    # robot state
    def _arm_q(self) -> np.ndarray:
        return self.data.qpos[self._arm_qpos].copy()

    def gripper_width(self) -> float:
        return float(np.sum(self.data.qpos[self._finger_qpos]))

    def arm_state(self) -> ArmState:
        return ArmState(
            q=self._arm_q().tolist(),
            dq=self.data.qvel[self._arm_qvel].tolist(),
            gripper_width=self.gripper_width(),
            sim_time=self.sim_time,
        )

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        site = self.model.site(scene.TCP_SITE).id
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()

    # trajectories
    def request_stop(self, reason: str) -> bool:
        """Stop the trajectory in flight (thread-safe); False when none is running."""
        if not self._executing:
            return False
        self._stop_requested = reason
        return True

    def execute(self, traj: JointTrajectory) -> ExecuteReply:
        self._stop_requested = None  # a stop asked for before this trajectory began is not for it
        self._executing = True
        try:
            return self._execute(traj)
        finally:
            self._executing = False

    def _execute(self, traj: JointTrajectory) -> ExecuteReply:
        q_now = self._arm_q()
        try:
            times, q_samples, dq_samples = self._checked_samples(traj, q_now)
        except SimError as exc:
            return self._execute_reply(False, 0.0, 0.0, [], str(exc))
        held = self.held_book() if traj.grasped_book_allowed else None
        held_geom = self._book_geom[held] if held is not None else None
        contacts: dict[tuple[str, str], Contact] = {}
        dt = self.model.opt.timestep
        start = self.sim_time
        max_error = 0.0
        step_times = np.minimum(np.arange(1, int(math.ceil(times[-1] / dt)) + 1) * dt, times[-1])
        q_des, dq_des = _interpolate(times, q_samples, dq_samples, step_times)
        targets = q_des + self._feedforward * dq_des
        for k in range(len(step_times)):
            self.data.ctrl[self._arm_act] = targets[k]
            self.step()
            lag = np.abs(q_des[k] - self.data.qpos[self._arm_qpos])
            max_error = max(max_error, float(np.max(lag)))
            self._record_contacts(contacts, held)
            self._advance_slip()
            push = self._held_push(held_geom) if held_geom is not None else 0.0
            if max_error > REFLEX_TRACKING_ERROR or push > REFLEX_HELD_PUSH_N or self._stop_requested is not None:
                return self._reflex_stop(start, step_times[k], lag, push, contacts, held)
        final = q_samples[-1]
        self.data.ctrl[self._arm_act] = final
        settle_deadline = self.sim_time + SETTLE_MAX_S
        while self.sim_time < settle_deadline and np.max(np.abs(self.data.qvel[self._arm_qvel])) > SETTLE_SPEED:
            self.step()
            self._record_contacts(contacts, held)
            self._advance_slip()
        return self._execute_reply(True, self.sim_time - start, max_error, list(contacts.values()), None)

    def _held_push(self, geom: int) -> float:
        """The largest horizontal normal force [N] on the held book from anything but the robot: being
        pushed against something. Friction is left out: a book dragged along its board is not a collision."""
        ncon = self.data.ncon
        pairs = self.data.contact.geom[:ncon]
        mine = (pairs[:, 0] == geom) | (pairs[:, 1] == geom)
        others = np.where(pairs[:, 0] == geom, pairs[:, 1], pairs[:, 0])
        strongest = 0.0
        for i in np.flatnonzero(mine & ~self._robot_geom[others]):
            mujoco.mj_contactForce(self.model, self.data, int(i), self._wrench)
            normal = self.data.contact.frame[i][:3]  # the contact frame's first axis, in world coordinates
            strongest = max(strongest, abs(float(self._wrench[0])) * float(np.hypot(normal[0], normal[1])))
        return strongest

    def _reflex_stop(
        self,
        start: float,
        t: float,
        lag: np.ndarray,
        push: float,
        contacts: dict[tuple[str, str], Contact],
        held: str | None,
    ) -> ExecuteReply:
        """Stop where the arm is and hold there: the rest of the trajectory is dropped. The reply says why:
        the collision reflex (a joint's lag, a push on the held book) or a stop request."""
        joint = int(np.argmax(lag))
        if push > REFLEX_HELD_PUSH_N:
            cause = f"stopped by the collision reflex at t={t:.2f}s: the held book was pushed sideways with {push:.1f} N (limit {REFLEX_HELD_PUSH_N:g} N)"
        elif lag[joint] > REFLEX_TRACKING_ERROR:
            cause = f"stopped by the collision reflex at t={t:.2f}s: {ARM_JOINTS[joint]} lagged its command by {lag[joint]:.3f} rad (limit {REFLEX_TRACKING_ERROR:g})"
        else:
            cause = f"stopped on request at t={t:.2f}s: {self._stop_requested}"
        self.data.ctrl[self._arm_act] = self._arm_q()
        for _ in range(self._steps(REFLEX_HOLD_S)):
            self.step()
            self._record_contacts(contacts, held)
            self._advance_slip()
        touched = [f"{c.robot_part}-{c.other}" for c in contacts.values()]
        if held is not None:
            touched += [
                f"{held} (held)-{self._geom_label(g)}" for g in self._touching(self._book_geom[held]) if not self._robot_geom[g]
            ]
        touched = ", ".join(dict.fromkeys(touched))
        message = f"{cause}{'; touching: ' + touched if touched else ''}"
        return self._execute_reply(False, self.sim_time - start, float(np.max(lag)), list(contacts.values()), message, stopped=True)

    def _touching(self, geom: int) -> list[int]:
        """The geoms `geom` is in contact with now."""
        return [int(b if a == geom else a) for a, b in self.data.contact.geom[: self.data.ncon] if geom in (a, b)]

    def _geom_label(self, geom: int) -> str:
        """A book by its id, a robot geom by its body, anything else by its geom name."""
        if geom in self._geom_book:
            return self._geom_book[geom]
        if self._robot_geom[geom]:
            return self._body_names[self.model.geom_bodyid[geom]]
        return self._geom_names[geom] or f"geom{geom}"

    def _execute_reply(
        self, ok: bool, duration: float, error: float, contacts: list[Contact], message: str | None, stopped: bool = False
    ) -> ExecuteReply:
        return ExecuteReply(
            ok=ok,
            duration_s=duration,
            max_tracking_error=error,
            final_q=self._arm_q().tolist(),
            contacts=contacts,
            stopped=stopped,
            error=message,
        )

    def _checked_samples(
        self, traj: JointTrajectory, q_now: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        times = np.array([s.t for s in traj.samples])
        q = np.array([s.q for s in traj.samples])
        has_dq = all(s.dq is not None for s in traj.samples)
        dq = np.array([s.dq for s in traj.samples]) if has_dq else None
        if not np.all(np.isfinite(q)) or (dq is not None and not np.all(np.isfinite(dq))):
            raise SimError("trajectory has non-finite values")
        low, high = q < Q_MIN - LIMIT_TOLERANCE, q > Q_MAX + LIMIT_TOLERANCE
        if low.any() or high.any():
            i, j = np.argwhere(low | high)[0]
            raise SimError(
                f"sample {i} (t={times[i]:.3f}s): {ARM_JOINTS[j]} = {q[i, j]:.4f} rad is outside its limits "
                f"[{Q_MIN[j]:.4f}, {Q_MAX[j]:.4f}]"
            )
        if dq is not None:
            fast = np.abs(dq) > V_MAX * VELOCITY_TOLERANCE
            if fast.any():
                i, j = np.argwhere(fast)[0]
                raise SimError(
                    f"sample {i} (t={times[i]:.3f}s): {ARM_JOINTS[j]} velocity {dq[i, j]:.3f} rad/s exceeds "
                    f"its limit {V_MAX[j]:.3f}"
                )
        if times[0] > 0:  # the arm moves from where it is to the first sample
            times = np.concatenate([[0.0], times])
            q = np.vstack([q_now, q])
            if dq is not None:
                dq = np.vstack([np.zeros(7), dq])
        else:
            gap = np.abs(q[0] - q_now)
            if gap.max() > START_TOLERANCE:
                j = int(np.argmax(gap))
                raise SimError(
                    f"trajectory starts {gap[j]:.3f} rad from the arm's position at {ARM_JOINTS[j]} "
                    f"(tolerance {START_TOLERANCE}); start at the current state or give the first sample t > 0"
                )
        if len(times) > 1:
            speed = np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
            fast = speed > V_MAX * VELOCITY_TOLERANCE
            if fast.any():
                i, j = np.argwhere(fast)[0]
                raise SimError(
                    f"between t={times[i]:.3f}s and t={times[i + 1]:.3f}s {ARM_JOINTS[j]} moves at "
                    f"{speed[i, j]:.3f} rad/s, over its limit {V_MAX[j]:.3f}"
                )
        return times, q, dq

    def _record_contacts(self, contacts: dict[tuple[str, str], Contact], held: str | None) -> None:
        ncon = self.data.ncon
        if ncon == 0:
            return
        pairs = self.data.contact.geom[:ncon]
        hits = self._reportable[pairs[:, 0], pairs[:, 1]]
        if not hits.any():  # the common case, checked every step: keep it to one lookup
            return
        for g1, g2 in pairs[hits]:
            part, other = (g1, g2) if self._robot_geom[g1] else (g2, g1)
            if held is not None and self._geom_book.get(other) == held:
                continue  # the book the hand holds
            other_name = self._geom_book.get(other) or self._geom_names[other]
            key = (self._body_names[self.model.geom_bodyid[part]], other_name)
            if key not in contacts:
                contacts[key] = Contact(robot_part=key[0], other=key[1], sim_time=self.sim_time)

    # gripper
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
            if squeeze and setpoint < half - GRIPPER_BLOCKED_LAG:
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
        self._restore_pads()
        self._slip_book = None
        self._drive_gripper(req.width / 2, req.speed, GRIPPER_MAX_FORCE, squeeze=False)
        return GripperReply(width=self.gripper_width(), holding=self.held_book() is not None, sim_time=self.sim_time)

    def gripper_grasp(self, req: GripperGrasp) -> GripperReply:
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
        return GripperReply(width=width, holding=holding, sim_time=self.sim_time)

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

    # camera
    def camera_intrinsics(self) -> CameraIntrinsics:
        c = self.cell.camera
        return CameraIntrinsics(width=c.width, height=c.height, fx=c.fx, fy=c.fy, cx=c.cx, cy=c.cy)

    def capture(self, req: CaptureRequest) -> CameraFrame:
        cam = self.cell.camera
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, cam.height, cam.width)
        renderer = self._renderer
        renderer.update_scene(self.data, camera=self._camera)
        rgb = self._degrade_color(renderer.render())
        depth_bytes = None
        if req.depth:
            renderer.enable_depth_rendering()
            try:
                renderer.update_scene(self.data, camera=self._camera)
                depth = self._degrade_depth(renderer.render().astype(np.float32))
            finally:
                renderer.disable_depth_rendering()
            depth_bytes = depth.tobytes()
        self._frame_id += 1
        return CameraFrame(
            intrinsics=self.camera_intrinsics(),
            rgb=np.ascontiguousarray(rgb, dtype=np.uint8).tobytes(),
            depth=depth_bytes,
            q=self._arm_q().tolist(),
            sim_time=self.sim_time,
            frame_id=self._frame_id,
        )

    def _degrade_color(self, rgb: np.ndarray) -> np.ndarray:
        """Sensor noise on each color channel, as a real camera's image has."""
        noise = self.settings.rgb_noise
        if noise <= 0:
            return rgb
        noisy = rgb + self._noise_rng.standard_normal(rgb.shape, dtype=np.float32) * noise
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)

    def _degrade_depth(self, depth: np.ndarray) -> np.ndarray:
        """Stereo-like depth: noise growing with depth squared, holes, nothing outside the working range."""
        cam = self.cell.camera
        noise = self.settings.depth_noise + self._faults.extra_depth_noise
        if noise > 0:
            depth = depth + self._noise_rng.normal(0.0, 1.0, depth.shape).astype(np.float32) * noise * depth**2
        holes = self.settings.depth_hole_fraction
        if holes > 0:  # holes come in blobs, as stereo matching fails on patches, not on single pixels
            coarse = self._noise_rng.random((depth.shape[0] // 8 + 1, depth.shape[1] // 8 + 1)) < holes
            mask = np.kron(coarse, np.ones((8, 8), dtype=bool))[: depth.shape[0], : depth.shape[1]]
            depth = np.where(mask, 0.0, depth)
        return np.where((depth >= cam.depth_min) & (depth <= cam.depth_max), depth, 0.0).astype(np.float32)

    # truth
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
        )

    @property
    def _camera_mount(self) -> pin.SE3:
        """The real optical frame in the mount frame: position nominal + offset, orientation R(offset) R(nominal)."""
        cam, faults = self.cell.camera, self._faults
        rotation = rpy_matrix(faults.camera_offset_rpy) @ rpy_matrix(cam.mount_rpy)
        return pin.SE3(rotation, np.add(cam.mount_xyz, faults.camera_offset_xyz))

    def _board_truth(self) -> Pose | None:
        """The board frame where the plate really is (the scene prints it with its y against the plate's)."""
        if self._board_body is None:
            return None
        board = self.cell.calibration_board
        plate = pin.SE3(self.data.xmat[self._board_body].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0]), self.data.xpos[self._board_body].copy())
        return as_pose(plate * charuco.plate_center(board).actInv(charuco.board_origin(board)))

    # a person in the cell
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

    # faults
    def inject_fault(self, fault: SimFault) -> None:
        f = self._faults
        if fault.slip_next_grasp is not None:
            f.slip_next_grasp = fault.slip_next_grasp
        if fault.slip_when is not None:
            f.slip_when = fault.slip_when
        if fault.camera_mount_offset_xyz is not None:
            f.camera_offset_xyz = fault.camera_mount_offset_xyz
        if fault.camera_mount_offset_rpy is not None:
            f.camera_offset_rpy = fault.camera_mount_offset_rpy
        if fault.camera_principal_offset_px is not None:
            f.principal_offset_px = fault.camera_principal_offset_px
        if fault.camera_focal_scale is not None:
            f.focal_scale = fault.camera_focal_scale
        if fault.depth_noise is not None:
            f.extra_depth_noise = fault.depth_noise
        self._apply_camera_faults()

    def faults(self) -> FaultReply:
        f = self._faults
        return FaultReply(
            slip_next_grasp=f.slip_next_grasp,
            slip_when=f.slip_when,
            camera_mount_offset_xyz=f.camera_offset_xyz,
            camera_mount_offset_rpy=f.camera_offset_rpy,
            camera_principal_offset_px=f.principal_offset_px,
            camera_focal_scale=f.focal_scale,
            depth_noise=f.extra_depth_noise,
        )

    def _apply_camera_faults(self) -> None:
        """The rendered camera sits at the real mount, with the real intrinsics; the config keeps the nominal
        ones others read. Intrinsics are in sensor metres of 1 um pixels, the principal point's sign is
        MuJoCo's (see scene.py)."""
        mount, f = self._camera_mount, self._faults
        self.model.cam_pos[self._camera] = mount.translation
        self.model.cam_quat[self._camera] = scene.camera_quat(mount.rotation)
        focal, principal = self._nominal_intrinsic[:2], self._nominal_intrinsic[2:]
        self.model.cam_intrinsic[self._camera] = np.concatenate([focal * f.focal_scale, principal - np.array(f.principal_offset_px) * 1e-6])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _interpolate(
    times: np.ndarray, q: np.ndarray, dq: np.ndarray | None, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Desired positions and velocities (len(t) x 7) at the times `t`: cubic Hermite when the samples
    carry velocities, else linear."""
    if len(times) == 1:
        return np.repeat(q[:1], len(t), axis=0), np.zeros((len(t), q.shape[1]))
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    h = (times[i + 1] - times[i])[:, None]
    s = (t - times[i])[:, None]
    s = s / h
    q0, q1 = q[i], q[i + 1]
    if dq is None:
        return q0 + s * (q1 - q0), (q1 - q0) / h
    v0, v1 = dq[i] * h, dq[i + 1] * h
    pos = (2 * s**3 - 3 * s**2 + 1) * q0 + (s**3 - 2 * s**2 + s) * v0 + (-2 * s**3 + 3 * s**2) * q1 + (s**3 - s**2) * v1
    vel = ((6 * s**2 - 6 * s) * q0 + (3 * s**2 - 4 * s + 1) * v0 + (-6 * s**2 + 6 * s) * q1 + (3 * s**2 - 2 * s) * v1) / h
    return pos, vel
