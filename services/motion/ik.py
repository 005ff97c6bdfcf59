"""Inverse kinematics of the Panda: closed form first, damped least squares on the SE(3) error to fall back.

The closed form (He & Liu 2021, from the `frankik` package) gives every solution for a fixed seventh
joint; sampling that joint over its range gives the arm's whole self-motion for a pose in well under a
millisecond. It misses poses with the elbow nearly straight, which the numeric solver still reaches.

The numeric step follows pinocchio's `examples/inverse-kinematics.py` (Jlog6-corrected frame Jacobian,
log6 error), with the damping growing with the error so that far-away starts take cautious
steps and near-converged ones take Gauss-Newton steps. Joint limits are enforced by clamping
after every step, with the joints held at a limit left out of the next step; restarts come first
from the seed, then from random in-limit configurations.
"""

from __future__ import annotations

from dataclasses import dataclass

import frankik
import numpy as np
import pinocchio as pin

from sonrt.robot_model import ArmModel, JointLimits

BASE_DAMPING = 1e-3
MAX_STEP = 0.5  # rad, largest change of any joint in one iteration
ITERATIONS = 60
# An attempt that ends this close to the goal is slow to converge (near a limit or a
# singularity), not wrong: it gets one more round of iterations before a restart.
NEAR_MISS_POS = 0.01  # m
NEAR_MISS_ROT = 0.05  # rad
# A restart from a random configuration that succeeds is kept, and the search goes on until
# this many are found, to choose the one nearest the preferred posture among them.
CANDIDATES_FROM_RANDOM = 3
# Joints nearer the middle of their range give more room for the next motion; this weight
# trades a solution's distance to the seed against its distance to the range middle.
MID_RANGE_WEIGHT = 0.1
# The seventh joint's samples for the closed form: about 0.1 rad apart over its range, finer than the
# 0.2 rad that makes two solutions distinct, so that no branch of the self-motion is skipped.
Q7_SAMPLES = 60
FLANGE_FRAME = "panda_link8"  # the frame the closed form solves for


@dataclass(frozen=True)
class IKResult:
    success: bool
    q: np.ndarray
    pos_err: float  # m, tool position error of `q`
    rot_err: float  # rad, tool orientation error of `q`
    iterations: int  # iterations spent over all restarts


def pose_error(arm: ArmModel, data: pin.Data, q: np.ndarray, target: pin.SE3, frame_id: int) -> tuple[float, float]:
    """Position [m] and orientation [rad] error of frame `frame_id` at `q` from `target`."""
    pin.framesForwardKinematics(arm.model, data, q)
    current = data.oMf[frame_id]
    pos = float(np.linalg.norm(current.translation - target.translation))
    rot = float(np.linalg.norm(pin.log3(current.rotation.T @ target.rotation)))
    return pos, rot


def flange_offset(arm: ArmModel, frame_id: int) -> pin.SE3 | None:
    """Frame `frame_id` seen from the flange, as the arm's model has it; None for a frame that does not
    move with the last joint (the closed form cannot place it)."""
    model = arm.model
    flange = model.getFrameId(FLANGE_FRAME)
    if model.frames[frame_id].parentJoint != model.frames[flange].parentJoint:
        return None
    data = model.createData()
    pin.framesForwardKinematics(model, data, arm.limits.middle)
    return data.oMf[flange].actInv(data.oMf[frame_id])


def closed_form(target: pin.SE3, offset: pin.SE3, q7: float, near: np.ndarray, limits: JointLimits) -> np.ndarray:
    """Every solution (up to 4, one per row) with the seventh joint at `q7` that puts the frame `offset`
    beyond the flange at `target`; none (an empty array) within the joint `limits` is possible."""
    flange = (target * offset.inverse()).homogeneous
    solutions = frankik.ik_full(flange, near, float(q7), False)
    solutions = solutions[~np.isnan(solutions).any(axis=1)]
    return solutions[np.all((solutions >= limits.q_min) & (solutions <= limits.q_max), axis=1)]


def polished(
    arm: ArmModel,
    data: pin.Data,
    q: np.ndarray,
    target: pin.SE3,
    tolerance: tuple[float, float],
    frame_id: int | None = None,
) -> np.ndarray | None:
    """`q` as it is where it reaches `target` within `tolerance` (position [m], rotation [rad]), else
    descended from; None when even that does not reach it. Near the shoulder's singularity the closed
    form loses digits."""
    frame_id = arm.tool_frame_id if frame_id is None else frame_id
    pos_err, rot_err = pose_error(arm, data, q, target, frame_id)
    if pos_err <= tolerance[0] and rot_err <= tolerance[1]:
        return q
    ok, q, *_ = _descend(arm, data, q, target, frame_id, *tolerance)
    return q if ok else None


def _attempt(
    arm: ArmModel, data: pin.Data, q0: np.ndarray, target: pin.SE3, frame_id: int, pos_tol: float, rot_tol: float
) -> tuple[bool, np.ndarray, float, float, int]:
    ok, q, pos_err, rot_err, spent = _descend(arm, data, q0, target, frame_id, pos_tol, rot_tol)
    if not ok and pos_err < NEAR_MISS_POS and rot_err < NEAR_MISS_ROT:
        ok, q, pos_err, rot_err, more = _descend(arm, data, q, target, frame_id, pos_tol, rot_tol)
        spent += more
    return ok, q, pos_err, rot_err, spent


def _damped_step(jac: np.ndarray, err: np.ndarray, damping: float) -> np.ndarray:
    return jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)


def _descend(
    arm: ArmModel, data: pin.Data, q0: np.ndarray, target: pin.SE3, frame_id: int, pos_tol: float, rot_tol: float
) -> tuple[bool, np.ndarray, float, float, int]:
    model, q_min, q_max = arm.model, arm.limits.q_min, arm.limits.q_max
    q = np.clip(q0, q_min, q_max)
    for it in range(1, ITERATIONS + 1):
        pin.framesForwardKinematics(model, data, q)
        current_to_target = data.oMf[frame_id].actInv(target)
        err = pin.log6(current_to_target).vector  # in the current tool frame
        # Errors as the tolerances mean them: the world distance and the rotation angle.
        pos_err = float(np.linalg.norm(target.translation - data.oMf[frame_id].translation))
        rot_err = float(np.linalg.norm(err[3:]))
        if pos_err <= pos_tol and rot_err <= rot_tol:
            return True, q, pos_err, rot_err, it - 1
        jac = pin.computeFrameJacobian(model, data, q, frame_id, pin.LOCAL)
        jac = pin.Jlog6(current_to_target.inverse()) @ jac
        damping = BASE_DAMPING * (1.0 + float(err @ err))
        step = _damped_step(jac, err, damping)
        # Joints at a limit that the step pushes further are taken out, so the others make up for
        # them instead of the clamp eating part of every step (slow zigzag near the limits).
        blocked = ((q <= q_min) & (step < 0)) | ((q >= q_max) & (step > 0))
        if blocked.any():
            jac[:, blocked] = 0.0
            step = _damped_step(jac, err, damping)
        biggest = float(np.max(np.abs(step)))
        if biggest > MAX_STEP:
            step *= MAX_STEP / biggest
        q = np.clip(pin.integrate(model, q, step), q_min, q_max)
    pos_err, rot_err = pose_error(arm, data, q, target, frame_id)
    return pos_err <= pos_tol and rot_err <= rot_tol, q, pos_err, rot_err, ITERATIONS


def posture_cost(q: np.ndarray, preferred: np.ndarray, limits: JointLimits) -> float:
    """How far `q` is from the preferred posture, with a pull towards the middle of the ranges."""
    spread = (q - limits.middle) / (limits.q_max - limits.q_min)
    return float(np.linalg.norm(q - preferred) + MID_RANGE_WEIGHT * np.linalg.norm(spread))


def solve_ik(
    arm: ArmModel,
    target: pin.SE3,
    q_seed: np.ndarray | None = None,
    *,
    frame_id: int | None = None,
    rng: np.random.Generator | None = None,
    max_restarts: int = 20,
    pos_tol: float = 1e-4,
    rot_tol: float = 1e-3,
) -> IKResult:
    """Joint angles that put `frame_id` (default: the tool frame) at `target`.

    The first attempt starts at `q_seed` (default: the middle of the joint ranges); if it converges,
    that solution is the answer, since a descent from the seed stays near it. Otherwise up to
    `max_restarts` attempts start from random in-limit configurations drawn from `rng` (seeded
    for determinism, default seed 0), and the successful one nearest the seed wins. When none
    converges, the result has `success=False` and the attempt with the smallest error.
    """
    frame_id = arm.tool_frame_id if frame_id is None else frame_id
    rng = np.random.default_rng(0) if rng is None else rng
    data = arm.model.createData()
    limits = arm.limits
    preferred = (
        limits.middle if q_seed is None else np.clip(np.asarray(q_seed, dtype=float), limits.q_min, limits.q_max)
    )

    ok, q, pos_err, rot_err, iterations = _attempt(arm, data, preferred, target, frame_id, pos_tol, rot_tol)
    if ok:
        return IKResult(True, q, pos_err, rot_err, iterations)

    best_failure = (pos_err + rot_err, q, pos_err, rot_err)
    successes: list[tuple[float, np.ndarray, float, float]] = []
    for _ in range(max_restarts):
        start = rng.uniform(limits.q_min, limits.q_max)
        ok, q, pos_err, rot_err, spent = _attempt(arm, data, start, target, frame_id, pos_tol, rot_tol)
        iterations += spent
        if ok:
            successes.append((posture_cost(q, preferred, limits), q, pos_err, rot_err))
            if len(successes) >= CANDIDATES_FROM_RANDOM:
                break
        elif pos_err + rot_err < best_failure[0]:
            best_failure = (pos_err + rot_err, q, pos_err, rot_err)
    if successes:
        _, q, pos_err, rot_err = min(successes, key=lambda s: s[0])
        return IKResult(True, q, pos_err, rot_err, iterations)
    _, q, pos_err, rot_err = best_failure
    return IKResult(False, q, pos_err, rot_err, iterations)


def ik_solutions(
    arm: ArmModel,
    target: pin.SE3,
    q_preferred: np.ndarray,
    *,
    frame_id: int | None = None,
    rng: np.random.Generator | None = None,
    attempts: int = 40,
    pos_tol: float = 1e-4,
    rot_tol: float = 1e-3,
    distinct: float = 0.2,
) -> list[np.ndarray]:
    """Distinct solutions (more than `distinct` rad apart in some joint), most comfortable first.

    For a motion that continues from the solution (a straight line, say), the nearest posture
    may run into a joint limit where another one would not: the caller tries them in order.
    They are the closed form's over the seventh joint's range, and a numeric descent from the preferred
    posture: near the shoulder's singularity (joint 2 at zero) the closed form splits the turn between
    joints 1 and 3 by geometry, where the descent finds the most comfortable split. Only when neither
    finds a solution, `attempts` - 1 more descents start from random postures drawn from `rng`.
    """
    frame_id = arm.tool_frame_id if frame_id is None else frame_id
    data = arm.model.createData()
    preferred = np.clip(np.asarray(q_preferred, dtype=float), arm.limits.q_min, arm.limits.q_max)
    ok, nearest, *_ = _attempt(arm, data, preferred, target, frame_id, pos_tol, rot_tol)
    found = _closed_form_solutions(arm, data, target, frame_id, preferred, pos_tol, rot_tol)
    found += [nearest] if ok else []
    if not found:
        found = random_restarts(arm, data, target, frame_id, rng, attempts - 1, pos_tol, rot_tol)
    ranked = sorted(found, key=lambda q: posture_cost(q, preferred, arm.limits))
    chosen: list[np.ndarray] = []
    for q in ranked:
        if all(np.max(np.abs(q - other)) > distinct for other in chosen):
            chosen.append(q)
    return chosen


def _closed_form_solutions(
    arm: ArmModel,
    data: pin.Data,
    target: pin.SE3,
    frame_id: int,
    preferred: np.ndarray,
    pos_tol: float,
    rot_tol: float,
) -> list[np.ndarray]:
    """The self-motion of the arm at `target`, sampled over the seventh joint (the preferred one's
    value among the samples), every branch of the closed form at each."""
    offset = flange_offset(arm, frame_id)
    if offset is None:
        return []
    limits = arm.limits
    q7s = np.append(np.linspace(limits.q_min[6], limits.q_max[6], Q7_SAMPLES), preferred[6])
    solutions = [q for q7 in q7s for q in closed_form(target, offset, q7, preferred, limits)]
    exact = (polished(arm, data, q, target, (pos_tol, rot_tol), frame_id) for q in solutions)
    return [q for q in exact if q is not None]


def random_restarts(
    arm: ArmModel,
    data: pin.Data,
    target: pin.SE3,
    frame_id: int,
    rng: np.random.Generator | None,
    attempts: int,
    pos_tol: float,
    rot_tol: float,
) -> list[np.ndarray]:
    """The solutions of `attempts` numeric descents from random postures."""
    rng = np.random.default_rng(0) if rng is None else rng
    found = []
    for _ in range(attempts):
        ok, q, *_ = _attempt(
            arm, data, rng.uniform(arm.limits.q_min, arm.limits.q_max), target, frame_id, pos_tol, rot_tol
        )
        if ok:
            found.append(q)
    return found
