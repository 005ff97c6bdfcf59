"""Motion primitives for the executive: view poses, pick and place, with two transfer strategies.

A primitive is a plan of steps (trajectories and gripper actions) built only from the cell
config and what perception reported (book centroids); every trajectory is timed within the
joint limits and densely collision-checked before it is returned.

- `via_home` (the paper's Algorithm 1): home before and after every pick and place.
- `direct` (default): from wherever the arm is (the retreat after a pick) straight to the next
  pre-grasp or pre-place, with intermediate configurations only where the straight move collides.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pinocchio as pin

from schemas.arm import CameraIntrinsics
from schemas.config import CellConfig, Robot
from schemas.motion import DEFAULT_SPEED_FACTOR, MotionRequest, Strategy
from schemas.settings import MotionSettings
from services.motion.calibration_views import (
    LIMIT_MARGIN_RAD,
    CalibrationView,
    nearest_neighbour_order,
    plan_calibration_views,
)
from services.motion.cartesian import straight_line
from services.motion.collision import (
    HELD_BOOK_CARRY_MARGIN,
    HELD_BOOK_MARGIN,
    Box,
    CollisionScene,
    book_boxes,
    fixture_boxes,
)
from services.motion.grasps import LIFT, TOOL_ROTATIONS, BookBox, pick_poses, place_poses, slot_center, way_out
from services.motion.ik import ik_solutions, posture_cost
from services.motion.ik_cache import IkCache, pose_key
from services.motion.trajectory import (
    Limits,
    Samples,
    TrajectoryError,
    concatenate,
    joint_motion,
    limit_violations,
    stationary,
)
from services.motion.views import derive_view_poses
from sonrt.robot_model import GRIPPER_MAX_WIDTH, ArmModel, load_arm_model


class PlanningError(Exception):
    """No plan: `kind` is "unreachable" (no IK, or no line the arm can follow) or "collision"."""

    def __init__(self, kind: str, message: str):
        super().__init__(f"{kind}: {message}")
        self.kind = kind
        self.message = message


@dataclass(frozen=True)
class Step:
    """One thing the robot does: follow a trajectory, or move/close the gripper to `width`."""

    kind: Literal["trajectory", "gripper_move", "gripper_grasp"]
    label: str
    trajectory: Samples | None = None
    width: float | None = None
    holding: bool = False  # the hand carries a book during this trajectory
    speed: float | None = None  # of the fingers, for gripper steps [m/s]


@dataclass
class MotionPlan:
    steps: list[Step]
    checks: list[str] = field(default_factory=list)  # what each trajectory was verified against

    @property
    def trajectories(self) -> list[Samples]:
        return [s.trajectory for s in self.steps if s.trajectory is not None]

    @property
    def duration(self) -> float:
        """Robot motion time of the trajectories [s] (gripper actions not included: the arm reports their time)."""
        return sum(t.duration for t in self.trajectories)

    @property
    def end(self) -> np.ndarray:
        return self.trajectories[-1].end


@functools.lru_cache(maxsize=8)
def arm_with_fingers(width: float, robot: Robot = "panda") -> ArmModel:
    """`robot`'s arm model with its fingers locked `width` apart (collision geometry differs, kinematics do not)."""
    return load_arm_model(min(max(width, 0.0), GRIPPER_MAX_WIDTH), robot)


@dataclass(frozen=True)
class _Candidate:
    cost: float
    rotation: str
    q: np.ndarray


class Planner:
    """Plans primitives in one cell; pure (no I/O), deterministic for a given `seed`."""

    def __init__(self, cell: CellConfig, seed: int = 0, settings: MotionSettings | None = None):
        self.settings = settings or MotionSettings.model_construct()  # the defaults, not the environment
        self.cell = cell
        self.shelf = cell.shelf
        self.home = np.array(cell.poses.home)
        self.open_arm = arm_with_fingers(GRIPPER_MAX_WIDTH, cell.robot)
        self.joint_limits = self.open_arm.limits  # the cell's robot's
        self.ik_cache: IkCache[list[_Candidate]] = IkCache()  # dropped with the planner (a config change)
        listed = cell.poses.views
        # One view pose per row: the config's, else derived from the shelf
        self.view_poses = (
            [np.array(q) for q in listed]
            if listed is not None
            else derive_view_poses(cell, self.open_arm, self._scene({}))
        )
        self.seed = seed

    # building blocks
    def opening(self, book: BookBox) -> float:
        """How far the hand opens to grasp or let go of `book`: its thickness and the clearance on each
        side, within the stroke. The collision checks keep assuming the full stroke (the wider hand)."""
        return min(book.thickness + 2 * self.settings.finger_clearance_m, GRIPPER_MAX_WIDTH)

    def _limits(self, speed_factor: float) -> Limits:
        settings = self.settings
        line = (settings.line_speed, settings.line_acceleration, settings.line_jerk)
        return Limits.official(speed_factor, settings.limit_share, line, self.joint_limits)

    def _rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def _scene(
        self,
        books: dict[str, tuple[np.ndarray, BookBox]],
        held: BookBox | None = None,
        held_margin: float = HELD_BOOK_CARRY_MARGIN,
    ) -> CollisionScene:
        """The scene with the arm open, or holding `held` with `held_margin` around it (less only where it is set down)."""
        obstacles: list[Box] = fixture_boxes(self.cell) + book_boxes(books)
        if held is None:
            return CollisionScene(self.open_arm, obstacles)
        return CollisionScene(arm_with_fingers(held.thickness, self.cell.robot), obstacles, held, held_margin)

    @staticmethod
    def _within(samples: Samples, limits: Limits, label: str) -> None:
        """Pieces joined while moving keep the limits across the join too."""
        broken = limit_violations(samples, limits)
        if broken:
            raise TrajectoryError(f"{label}: breaks the {', '.join(broken)} limits where its pieces join")

    def _checked(
        self, samples: Samples, scene: CollisionScene, limits: Limits, label: str, checks: list[str]
    ) -> Samples:
        """`samples` once verified within `limits` and collision-free; what was verified goes into `checks`."""
        broken = limit_violations(samples, limits)
        if broken:
            raise TrajectoryError(f"{label}: breaks the {', '.join(broken)} limits")
        result = scene.check_path(samples.q)
        if not result.ok:
            raise PlanningError("collision", f"{label}: {', '.join(f'{a}-{b}' for a, b in result.pairs)}")
        checks.append(
            f"{label}: limits ok, {result.checked} configurations collision-free (spacing <= {result.max_spacing * 1e3:.1f} mm)"
        )
        return samples

    def connect(
        self,
        q_from: np.ndarray,
        q_to: np.ndarray,
        scene: CollisionScene,
        limits: Limits,
        label: str,
        checks: list[str],
        v_to: np.ndarray | None = None,
        v_from: np.ndarray | None = None,
    ) -> Samples:
        """A collision-free joint motion, straight if possible, else through one intermediate configuration;
        it leaves with the joint velocity `v_from` and arrives with `v_to` (default: at rest)."""
        q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
        moving = {"v_start": v_from, "v_goal": v_to}
        try:
            return self._checked(joint_motion([q_from, q_to], limits, **moving), scene, limits, label, checks)
        except PlanningError:
            pass
        rng = self._rng()
        middle = (q_from + q_to) / 2
        vias = [*self.view_poses, self.home]
        spread, count = self.settings.detour_spread_rad, self.settings.detour_candidates
        # inside the ranges by a margin: an FR3 may not move at all at its limits (its velocity bound is 0 there)
        low, high = self.joint_limits.q_min + LIMIT_MARGIN_RAD, self.joint_limits.q_max - LIMIT_MARGIN_RAD
        vias += [np.clip(middle + rng.normal(0.0, spread, 7), low, high) for _ in range(count)]
        vias.sort(key=lambda v: float(np.linalg.norm(v - q_from) + np.linalg.norm(q_to - v)))
        for via in vias:
            if scene.in_collision(via):
                continue
            try:
                samples = joint_motion([q_from, via, q_to], limits, **moving)
                return self._checked(samples, scene, limits, f"{label} (via an intermediate configuration)", checks)
            except (TrajectoryError, PlanningError):
                continue
        raise PlanningError("collision", f"{label}: no collision-free motion found, straight or with a detour")

    def _candidates(self, poses_for_rotation, anchor: str, book: BookBox) -> list[_Candidate]:
        """IK solutions of the anchor pose of each tool rotation, most comfortable first (services/motion/
        ik_cache.py: kept for a pose asked again)."""
        targets: dict[str, pin.SE3] = {r: getattr(poses_for_rotation(r), anchor) for r in TOOL_ROTATIONS}
        key = (anchor, book, tuple(pose_key(t) for t in targets.values()))  # the cache is this cell's, its robot's

        def solve() -> list[_Candidate]:
            candidates = []
            for rotation, target in targets.items():
                for q in ik_solutions(self.open_arm, target, self.home, rng=self._rng()):
                    candidates.append(_Candidate(posture_cost(q, self.home, self.joint_limits), rotation, q))
            return sorted(candidates, key=lambda c: c.cost)[: self.settings.ik_candidates]

        candidates = self.ik_cache.get(key, solve)
        if not candidates:
            raise PlanningError("unreachable", f"no IK solution for the {anchor} pose")
        return candidates

    @staticmethod
    def _free_at(q: np.ndarray, scene: CollisionScene, label: str) -> None:
        """Fail fast where the grasp or place configuration itself collides."""
        pairs = scene.colliding_pairs(q)
        if pairs:
            raise PlanningError("collision", f"{label}: {', '.join(f'{a}-{b}' for a, b in pairs)}")

    # requests
    def book_of(self, size: tuple[float, ...] | None) -> BookBox:
        """The given size, else the largest of the cell's books (the conservative choice for collisions)."""
        return BookBox(*(size if size is not None else self.cell.book_size()))

    def plan(self, request: MotionRequest, q_start: np.ndarray, fingers: float | None = None) -> MotionPlan:
        """The plan a validated request asks for, from `q_start` with the fingers `fingers` apart (if known)."""
        if request.slot is not None and request.slot >= self.shelf.num_slots:
            raise ValueError(f"slot {request.slot} outside 0..{self.shelf.num_slots - 1}")
        q_start = np.asarray(q_start, dtype=float)
        limits = self.joint_limits
        if not limits.within(q_start, 1e-6):
            raise ValueError(f"start configuration {np.round(q_start, 4).tolist()} is outside the joint limits")
        q_start = np.clip(q_start, limits.q_min, limits.q_max)
        books = {f"book{i}": (np.array(o.centroid), self.book_of(o.size)) for i, o in enumerate(request.obstacles)}
        book = self.book_of(request.book_size)
        options = {"speed_factor": request.speed_factor}
        if request.primitive == "pick":
            return self.pick(
                q_start, np.array(request.centroid), book, books, strategy=request.strategy, fingers=fingers, **options
            )
        if request.primitive == "place":
            return self.place(
                q_start, request.slot, book, books, strategy=request.strategy, then_view=request.row, **options
            )
        held = book if request.holding else None
        if request.primitive == "home":
            return self.move_to(q_start, self.home, books, held=held, label="home", **options)
        if request.primitive == "joints":
            q_goal = np.asarray(request.q_goal, dtype=float)
            if not limits.within(q_goal):
                raise ValueError(f"goal configuration {np.round(q_goal, 4).tolist()} is outside the joint limits")
            return self.move_to(q_start, q_goal, books, held=held, label="joints", **options)
        return self.view(q_start, request.row, books, held=held, **options)

    def calibration_views(
        self,
        count: int,
        mount_from_camera: pin.SE3,
        mount_frame: str,
        q_start: np.ndarray,
        intrinsics: CameraIntrinsics | None = None,
    ) -> list[CalibrationView]:
        """Views of the calibration board for hand-eye calibration (see `calibration_views`) in images of
        `intrinsics` (the camera's, from `camera/info`; default: the cell config's, the simulator's camera),
        ordered for travel from `q_start`; IK starts from home, which already looks down at the table."""
        k = self.cell.camera.intrinsics if intrinsics is None else intrinsics
        scene, rng = self._scene({}), self._rng()
        views = plan_calibration_views(
            self.cell, self.open_arm, scene, mount_from_camera, mount_frame, count, self.home, rng, k
        )
        return nearest_neighbour_order(views, np.asarray(q_start, float))

    # primitives
    def move_to(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        books: dict[str, tuple[np.ndarray, BookBox]],
        *,
        held: BookBox | None = None,
        speed_factor: float = DEFAULT_SPEED_FACTOR,
        label: str = "move",
    ) -> MotionPlan:
        checks: list[str] = []
        limits, scene = self._limits(speed_factor), self._scene(books, held)
        # it may start with the book just above a board
        out_scene = scene if held is None else self._scene(books, held, HELD_BOOK_MARGIN)
        out = self._way_out(q_start, out_scene, limits, held, checks)
        traj = out.then(self.connect(out.end, q_goal, scene, limits, label, checks))
        return MotionPlan([Step("trajectory", label, traj, holding=held is not None)], checks)

    def _way_out(
        self, q_start: np.ndarray, scene: CollisionScene, limits: Limits, held: BookBox | None, checks: list[str]
    ) -> Samples:
        """A straight line back out of the shelf when the hand starts inside it, else staying put."""
        data = self.open_arm.model.createData()
        pin.framesForwardKinematics(self.open_arm.model, data, q_start)
        target = way_out(self.shelf, data.oMf[self.open_arm.tool_frame_id], held)
        if target is None:
            return stationary(q_start)
        line = straight_line(self.open_arm, q_start, target, limits)
        try:
            return self._checked(line, scene, limits, "back out of the shelf", checks)
        except PlanningError:
            if held is None:
                raise
        # The held book still rests on its board: a pick stopped between its close and its lift (its
        # motion service died, say). Lift it as the pick would have (the hand and the shelf checked:
        # the book between the fingers touches its board at the start), then back out.
        tool = data.oMf[self.open_arm.tool_frame_id]
        lifted = pin.SE3(tool.rotation.copy(), tool.translation + np.array([0.0, 0.0, LIFT]))
        up = self._checked(
            straight_line(self.open_arm, q_start, lifted, limits),
            self._scene({}),
            limits,
            "lift the held book off its board",
            checks,
        )
        out = straight_line(self.open_arm, up.end, way_out(self.shelf, lifted, held) or lifted, limits)
        return up.then(self._checked(out, scene, limits, "back out of the shelf", checks))

    def view(
        self,
        q_start: np.ndarray,
        row: int,
        books,
        *,
        held: BookBox | None = None,
        speed_factor: float = DEFAULT_SPEED_FACTOR,
    ) -> MotionPlan:
        if not 0 <= row < len(self.view_poses):
            raise ValueError(f"row {row} outside 0..{len(self.view_poses) - 1}")
        return self.move_to(
            q_start, self.view_poses[row], books, held=held, speed_factor=speed_factor, label=f"view row {row}"
        )

    def pick(
        self,
        q_start: np.ndarray,
        centroid: np.ndarray,
        book: BookBox,
        others: dict[str, tuple[np.ndarray, BookBox]],
        *,
        strategy: Strategy = "direct",
        speed_factor: float = DEFAULT_SPEED_FACTOR,
        fingers: float | None = None,
    ) -> MotionPlan:
        """Open, go to the pre-grasp, approach, grasp, lift, retreat (and home, with `via_home`). The hand
        opens to `opening(book)`, or stays as wide as it is (`fingers`) when that is wider: a hand that
        closes before the grasp would look like a grasp begun to whoever watches its width."""
        open_width = self.opening(book) if fingers is None else max(self.opening(book), min(fingers, GRIPPER_MAX_WIDTH))
        centroid = np.asarray(centroid, dtype=float)
        limits, fly = self._limits(speed_factor), self.settings.flying_share
        open_scene = self._scene({**others, "target": (centroid, book)})
        carry_scene = self._scene(others, held=book)
        # Lifting starts with the held book on its board: the book is checked from the retreat on.
        lift_scene = CollisionScene(
            arm_with_fingers(book.thickness, self.cell.robot), fixture_boxes(self.cell) + book_boxes(others)
        )

        def attempt(candidate: _Candidate, checks: list[str]) -> list[Step]:
            poses = pick_poses(self.shelf, centroid, book, candidate.rotation)
            self._free_at(candidate.q, open_scene, "grasp")
            approach = straight_line(self.open_arm, candidate.q, poses.pre_grasp, limits, flying=fly).reversed()
            self._checked(approach, open_scene, limits, "approach", checks)
            lift = self._checked(
                straight_line(self.open_arm, candidate.q, poses.lift, limits), lift_scene, limits, "lift", checks
            )
            retreat = straight_line(self.open_arm, lift.end, poses.retreat, limits)
            self._checked(retreat, carry_scene, limits, "retreat", checks)
            to_pre_grasp = self._transfer(
                q_start, approach.start, open_scene, limits, strategy, "to pre-grasp", checks, None, v_to=approach.dq[0]
            )
            self._within(concatenate([to_pre_grasp, approach]), limits, "pre-grasp and approach")
            after = [lift, retreat]
            if strategy == "via_home":
                after.append(self.connect(retreat.end, self.home, carry_scene, limits, "retreat to home", checks))
            return [
                Step("gripper_move", "open", width=open_width, speed=self.settings.gripper_speed),
                Step("trajectory", "pre-grasp and approach", concatenate([to_pre_grasp, approach])),
                Step("gripper_grasp", "grasp", width=book.thickness, speed=self.settings.gripper_speed),
                Step("trajectory", "lift and retreat", concatenate(after), holding=True),
            ]

        candidates = self._candidates(lambda r: pick_poses(self.shelf, centroid, book, r), "grasp", book)
        return _first_feasible(candidates, attempt, "no grasp the arm can approach and retreat from")

    def place(
        self,
        q_start: np.ndarray,
        slot: int,
        book: BookBox,
        others: dict[str, tuple[np.ndarray, BookBox]],
        *,
        strategy: Strategy = "direct",
        speed_factor: float = DEFAULT_SPEED_FACTOR,
        then_view: int | None = None,
    ) -> MotionPlan:
        """Go to the pre-place with the held book, insert, lower, release, retreat (and home, with `via_home`);
        with `then_view`, on to that row's view pose, the retreat flying into the way there."""
        if then_view is not None and not 0 <= then_view < len(self.view_poses):
            raise ValueError(f"row {then_view} outside 0..{len(self.view_poses) - 1}")
        limits, fly = self._limits(speed_factor), self.settings.flying_share
        carry_scene = self._scene(others, held=book)
        set_down_scene = self._scene(others, held=book, held_margin=HELD_BOOK_MARGIN)  # 3 mm above the board
        placed_scene = self._scene({**others, "placed": (slot_center(self.shelf, slot, book), book)})

        def attempt(candidate: _Candidate, checks: list[str]) -> list[Step]:
            poses = place_poses(self.shelf, slot, book, candidate.rotation)
            self._free_at(candidate.q, set_down_scene, "place")
            lower = straight_line(self.open_arm, candidate.q, poses.inserted, limits).reversed()
            insert = straight_line(self.open_arm, lower.start, poses.pre_place, limits, flying=fly).reversed()
            self._checked(insert, carry_scene, limits, "insert", checks)
            self._checked(lower, set_down_scene, limits, "lower", checks)
            flying_on = then_view is not None and strategy == "direct"
            retreat = straight_line(self.open_arm, candidate.q, poses.retreat, limits, flying=fly if flying_on else 0.0)
            self._checked(retreat, placed_scene, limits, "retreat", checks)
            to_pre_place = self._transfer(
                q_start,
                insert.start,
                carry_scene,
                limits,
                strategy,
                "to pre-place",
                checks,
                book,
                set_down_scene,
                v_to=insert.dq[0],
            )
            self._within(concatenate([to_pre_place, insert, lower]), limits, "pre-place, insert and lower")
            after = [retreat]
            if strategy == "via_home":
                after.append(self.connect(retreat.end, self.home, placed_scene, limits, "retreat to home", checks))
            if then_view is not None:
                view, label = self.view_poses[then_view], f"on to view row {then_view}"
                after.append(
                    self.connect(after[-1].end, view, placed_scene, limits, label, checks, v_from=after[-1].dq[-1])
                )
                self._within(concatenate(after), limits, f"retreat, {label}")
            return [
                Step(
                    "trajectory",
                    "pre-place, insert and lower",
                    concatenate([to_pre_place, insert, lower]),
                    holding=True,
                ),
                Step("gripper_move", "release", width=self.opening(book), speed=self.settings.gripper_speed),
                Step("trajectory", "retreat", concatenate(after)),
            ]

        candidates = self._candidates(lambda r: place_poses(self.shelf, slot, book, r), "place", book)
        return _first_feasible(candidates, attempt, "no place pose the arm can insert to and retreat from")

    def _transfer(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        scene: CollisionScene,
        limits: Limits,
        strategy: Strategy,
        label: str,
        checks: list[str],
        held: BookBox | None,
        out_scene: CollisionScene | None = None,
        v_to: np.ndarray | None = None,
    ) -> Samples:
        """From `q_start` (backing out of the shelf first if the hand is in it, checked in `out_scene`) to
        `q_goal`, arriving with the joint velocity `v_to`; via home with `via_home`."""
        out = self._way_out(q_start, out_scene or scene, limits, held, checks)
        if strategy == "via_home" and not np.allclose(out.end, self.home, atol=1e-3):
            to_home = out.then(self.connect(out.end, self.home, scene, limits, f"{label}: to home", checks))
            return to_home.then(self.connect(self.home, q_goal, scene, limits, f"{label}: from home", checks, v_to))
        return out.then(self.connect(out.end, q_goal, scene, limits, label, checks, v_to))


def _first_feasible(
    candidates: list[_Candidate], attempt: Callable[[_Candidate, list[str]], list[Step]], what: str
) -> MotionPlan:
    """The plan of the first candidate whose every part can be planned and checked."""
    errors: list[Exception] = []
    for candidate in candidates:
        checks: list[str] = []
        try:
            return MotionPlan(attempt(candidate, checks), checks)
        except (TrajectoryError, PlanningError) as exc:
            errors.append(exc)
    raise _failure(what, errors)


def _failure(what: str, errors: list[Exception]) -> PlanningError:
    """ "collision" when the arm could get there but the scene was in the way, else "unreachable"."""
    blocked = any(isinstance(e, PlanningError) and e.kind == "collision" for e in errors)
    reasons = "; ".join(dict.fromkeys(str(e) for e in errors[:3]))
    return PlanningError("collision" if blocked else "unreachable", f"{what} ({reasons})")
