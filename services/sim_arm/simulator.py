"""The simulated cell: a pure class (no Zenoh) that offers what a Panda driver offers, plus sim-only truth.

Physics is MuJoCo contact dynamics throughout: a book moves only because fingers squeeze it, the shelf
carries it or gravity pulls it. One thread must own an instance (MuJoCo data is not thread-safe).

This module builds the model and owns stepping, pacing and resets; each other concern is a mixin of its
own file: the arm and its reflex (arm.py), the hand and its slips (gripper.py), the camera and its
degradation (camera.py), truth, a person and faults (truth.py).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import mujoco
import numpy as np

from schemas.arm import ArmState
from schemas.common import Token
from schemas.config import CellConfig
from schemas.settings import SimSettings
from services.sim_arm import scene
from services.sim_arm.arm import ArmMotion
from services.sim_arm.camera import Camera
from services.sim_arm.errors import SimError, SlotBlocked
from services.sim_arm.gripper import GRIPPER_MIN_WIDTH_HOLDING, SLIP_SUBSTEPS, Gripper
from services.sim_arm.truth import RESET_SETTLE_S, UPRIGHT, MotionRecord, Truth, _Faults
from sonrt.config import load_cell_config
from sonrt.robot_model import ARM_JOINTS, FINGER_JOINTS

__all__ = ["SimError", "Simulator", "SlotBlocked"]  # the errors are raised from the mixins too

PARK_X = -0.8  # m: books not in the layout wait on the floor behind the robot, out of every view
# Paced physics waits for the wall clock once per slice, not after every 2 ms step (a sleep and a wake
# 500 times a second cost the process more than the steps did); one slice is the idle loop's (IDLE_SLICE_S in service.py).
PACE_SLICE_S = 0.02


class Simulator(ArmMotion, Gripper, Camera, Truth):
    def __init__(self, cell: CellConfig | None = None, settings: SimSettings | None = None):
        self.cell = cell or load_cell_config()
        self.settings = (
            settings or SimSettings()
        )  # the realistic camera; tests that need exact images ask for SimSettings.ideal()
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
        world = [
            book for book, _ in scene.world_books(self.cell)
        ]  # the cell's books and the strangers a person may bring
        book_geom = np.isin(m.geom_bodyid, [m.body(scene.book_body(b.id)).id for b in world])
        self._board_body = m.body(scene.CALIBRATION_BOARD).id if self.cell.calibration_board is not None else None
        board_geom = m.geom_bodyid == self._board_body
        obstacle = shelf_geom | book_geom | board_geom
        # Contacts an execution reports: a robot geom against the shelf or a book, either way round.
        self._reportable = np.outer(self._robot_geom, obstacle) | np.outer(obstacle, self._robot_geom)
        self._geom_names = [mujoco.mj_id2name(m, name.mjOBJ_GEOM, g) for g in range(m.ngeom)]
        self._body_names = [mujoco.mj_id2name(m, name.mjOBJ_BODY, b) for b in range(m.nbody)]

        self._books = {b.id: b for b in world}
        self._book_body = {b.id: m.body(scene.book_body(b.id)).id for b in world}
        self._book_geom = {b.id: m.geom(scene.book_body(b.id)).id for b in world}
        self._geom_book = {g: bid for bid, g in self._book_geom.items()}
        self._book_qpos = {b.id: m.jnt_qposadr[m.joint(f"{scene.book_body(b.id)}_free").id] for b in world}
        self._book_qvel = {b.id: m.jnt_dofadr[m.joint(f"{scene.book_body(b.id)}_free").id] for b in world}

        self._in_play: list[str] = []
        self._faults = _Faults()
        self._motions = MotionRecord()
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
        self._next_pace = 0.0  # sim time of the next wait for the wall clock
        self.reset(seed=0)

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
            if self.settings.realtime and self.data.time >= self._next_pace - half_step:
                self._next_pace = self.data.time + PACE_SLICE_S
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
        self._motions = MotionRecord()
        home = np.array(self.cell.poses.home)
        self.data.qpos[self._arm_qpos] = home
        self.data.ctrl[self._arm_act] = home
        self.data.qpos[self._finger_qpos] = scene.GRIPPER_HALF_STROKE
        self.data.ctrl[self._gripper_act] = scene.GRIPPER_HALF_STROKE
        self._in_play = [bid for bid in assignment if bid is not None]
        parked = [bid for bid in self._books if bid not in self._in_play]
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

    def _set_book_pose(
        self, book_id: str, position: tuple[float, float, float], orientation: tuple[float, ...] = UPRIGHT
    ) -> None:
        adr, vadr = self._book_qpos[book_id], self._book_qvel[book_id]
        self.data.qpos[adr : adr + 3] = position
        self.data.qpos[adr + 3 : adr + 7] = orientation
        self.data.qvel[vadr : vadr + 6] = 0.0

    def _vary_lighting(self, seed: int | None) -> None:
        amount = self.settings.lighting_variation
        if amount <= 0:
            return
        # A seeded reset lights the scene the same way every time; otherwise the noise stream decides.
        rng = self._noise_rng if seed is None else np.random.default_rng(seed + 1_000_003)
        scale = 1.0 + amount * rng.uniform(-1.0, 1.0, size=(len(self._lights), 1))
        self.model.light_diffuse[self._lights] = np.clip(self._light_diffuse * scale, 0.0, 1.0)

    def _arm_q(self) -> np.ndarray:
        return self.data.qpos[self._arm_qpos].copy()

    def arm_state(self) -> ArmState:
        return ArmState(
            q=self._arm_q().tolist(),
            dq=self.data.qvel[self._arm_qvel].tolist(),
            gripper_width=self.gripper_width(),
            sim_time=self.sim_time,
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
