"""Straight-line tool motions (approach, insertion, lift, retreat near the shelf).

The tool's progress along the line is a jerk-limited 1-D ruckig profile at the tool's limits (Franka's
Cartesian ones, in `Limits.tool`); every sample of it is solved by the closed-form IK, with the seventh
joint where the least-norm joint velocity of the previous sample takes it, and the solution nearest the
previous sample: the joints follow one continuous branch, as a least-squares descent seeded from the
previous sample would, and the hand stays on the line (the arm interpolates linearly between samples
4 ms apart, which is checked too). Where the closed form cannot follow the line (no branch near the
previous sample, or a sample short of the line's tolerance: near the shoulder's singularity, about a
quarter of the lines of a pick and place), the whole line is solved numerically instead, each sample
seeded from the previous one. When the joint limits do not hold, the line is run more slowly.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from ruckig import DurationDiscretization, InputParameter, Result, Ruckig, Trajectory

from services.motion.ik import closed_form, flange_offset, pose_error, solve_ik
from services.motion.trajectory import (
    SAMPLE_PERIOD,
    Limits,
    Samples,
    TrajectoryError,
    limit_ratios,
    limit_violations,
    sample_times,
)
from sonrt.robot_model import ArmModel

# A line that breaks the joint limits is run again, slower by what the worst excess asks for
# (time scaling by f divides velocity by f, acceleration by f^2, jerk by f^3), with this margin.
SLOWDOWN_MARGIN = 0.97
MAX_SLOWDOWNS = 8
MAX_DRIFT = 0.005  # m, the hand's largest distance from the line
# The IK for line samples is tighter than the general tolerance: its error is noise in the
# finite-difference velocity, acceleration and jerk of the trajectory.
LINE_POS_TOL = 1e-10
LINE_ROT_TOL = 1e-9
# A sample whose joints move more than this from the previous one has jumped to another IK branch.
MAX_JOINT_STEP = 0.05  # rad per sample


class CartesianError(TrajectoryError):
    """A line the arm cannot follow: a sample without IK solution, a branch jump, or drift."""


def _progress_profile(length: float, tool: tuple[float, float, float], period: float, end_speed: float) -> Trajectory:
    """From rest to `length`, arriving at `end_speed`."""
    params = InputParameter(1)
    params.current_position = [0.0]
    params.target_position, params.target_velocity = [length], [end_speed]
    params.max_velocity, params.max_acceleration, params.max_jerk = ([v] for v in tool)
    params.duration_discretization = DurationDiscretization.Discrete
    profile = Trajectory(1)
    result = Ruckig(1, period).calculate(params, profile)
    if result not in (Result.Working, Result.Finished):
        raise CartesianError(f"ruckig could not time the line: {result}")
    return profile


def _length(start: pin.SE3, goal: pin.SE3) -> float:
    """Rotation counts as the distance the tool's fingertips (about 0.1 m off the wrist) travel."""
    return max(
        float(np.linalg.norm(goal.translation - start.translation)),
        0.1 * float(np.linalg.norm(pin.log3(start.rotation.T @ goal.rotation))),
    )


def flying_speed(length: float, tool: tuple[float, float, float], share: float) -> float:
    """`share` of the speed a line of `length` from rest could end at (top speed, or what the
    acceleration gives over the length, whichever is lower)."""
    speed, acceleration, _ = tool
    return share * min(speed, float(np.sqrt(acceleration * length)))


def _pose_at(start: pin.SE3, goal: pin.SE3, fraction: float) -> pin.SE3:
    rotation = start.rotation @ pin.exp3(fraction * pin.log3(start.rotation.T @ goal.rotation))
    return pin.SE3(rotation, start.translation + fraction * (goal.translation - start.translation))


def distance_to_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    direction = b - a
    span = float(direction @ direction)
    if span == 0.0:
        return np.linalg.norm(points - a, axis=1)
    along = np.clip((points - a) @ direction / span, 0.0, 1.0)
    return np.linalg.norm(points - (a + along[:, None] * direction), axis=1)


def tool_positions(arm: ArmModel, qs: np.ndarray) -> np.ndarray:
    data = arm.model.createData()
    out = np.empty((len(qs), 3))
    for i, q in enumerate(qs):
        pin.framesForwardKinematics(arm.model, data, q)
        out[i] = data.oMf[arm.tool_frame_id].translation
    return out


def line_drift(arm: ArmModel, samples: Samples, start: pin.SE3, goal: pin.SE3) -> float:
    """Largest distance of the tool from the line, at the samples and halfway between them."""
    halfway = (samples.q[1:] + samples.q[:-1]) / 2
    points = tool_positions(arm, np.concatenate([samples.q, halfway]))
    return float(np.max(distance_to_segment(points, start.translation, goal.translation)))


def _follow(
    arm: ArmModel,
    q_start: np.ndarray,
    start: pin.SE3,
    goal: pin.SE3,
    tool: tuple[float, float, float],
    period: float,
    end_speed: float,
) -> Samples:
    length = _length(start, goal)
    profile = _progress_profile(length, tool, period, end_speed)
    times = sample_times(profile.duration, period)
    progress = np.array([profile.at_time(float(t))[:2] for t in times])[:, :, 0]  # (s, ds) per sample
    fractions = progress[:, 0] / length if length > 0 else np.ones(len(times))
    rates = progress[:, 1] / length if length > 0 else np.zeros(len(times))
    poses = [_pose_at(start, goal, float(f)) for f in fractions]
    data = arm.model.createData()
    try:
        return _closed_form_line(arm, data, q_start, poses, times, rates, (start, goal))
    except _NoClosedForm:
        qs = _numeric_line(arm, q_start, poses, fractions)
    # Joint velocity from the tool velocity: dq = J^+ v, with the line's direction and speed.
    dqs = np.array([_joint_velocity(arm, data, q, start, goal, r) for q, r in zip(qs, rates)])
    return Samples(times, qs, dqs)


class _NoClosedForm(Exception):
    pass


def _closed_form_line(
    arm: ArmModel,
    data: pin.Data,
    q_start: np.ndarray,
    poses: list[pin.SE3],
    times: np.ndarray,
    rates: np.ndarray,
    line: tuple[pin.SE3, pin.SE3],
) -> Samples:
    """The line's samples by the closed form; `_NoClosedForm` where it cannot follow the line (no branch
    near the previous sample, or short of the line's tolerance)."""
    offset = flange_offset(arm, arm.tool_frame_id)
    if offset is None:
        raise _NoClosedForm
    q = np.asarray(q_start, dtype=float)
    qs, dqs = np.empty((len(poses), len(q))), np.empty((len(poses), len(q)))
    dq = np.zeros(len(q))
    for i, pose in enumerate(poses):
        q7 = q[6] + dq[6] * (times[i] - times[i - 1]) if i else q[6]
        solutions = closed_form(pose, offset, q7, q, arm.limits)
        if len(solutions) == 0:
            raise _NoClosedForm
        nearest = solutions[np.argmin(np.max(np.abs(solutions - q), axis=1))]
        if np.max(np.abs(nearest - q)) > MAX_JOINT_STEP:
            raise _NoClosedForm
        # Short of the tolerance is near the shoulder's singularity, where the closed form's split of a
        # turn between joints 1 and 3 swings with the smallest change of the seventh joint: the
        # least-squares samples keep that split steady, polished closed-form ones do not (measured on
        # the 60 plans of test_primitives_in_sim: 37% more robot time).
        pos_err, rot_err = pose_error(arm, data, nearest, pose, arm.tool_frame_id)
        if pos_err > LINE_POS_TOL or rot_err > LINE_ROT_TOL:
            raise _NoClosedForm
        qs[i] = q = nearest
        dqs[i] = dq = _joint_velocity(arm, data, q, *line, rates[i])
    return Samples(times, qs, dqs)


def _numeric_line(arm: ArmModel, q_start: np.ndarray, poses: list[pin.SE3], fractions: np.ndarray) -> np.ndarray:
    q = np.asarray(q_start, dtype=float)
    qs = np.empty((len(poses), len(q)))
    for i, (pose, fraction) in enumerate(zip(poses, fractions)):
        result = solve_ik(arm, pose, q, max_restarts=0, pos_tol=LINE_POS_TOL, rot_tol=LINE_ROT_TOL)
        if not result.success:
            raise CartesianError(f"no IK solution {fraction:.0%} along the line (error {result.pos_err * 1e3:.2f} mm)")
        if np.max(np.abs(result.q - q)) > MAX_JOINT_STEP:
            raise CartesianError(
                f"the joints jump {np.max(np.abs(result.q - q)):.3f} rad {fraction:.0%} along the line"
            )
        qs[i] = q = result.q
    return qs


def _joint_velocity(
    arm: ArmModel, data: pin.Data, q: np.ndarray, start: pin.SE3, goal: pin.SE3, fraction_rate: float
) -> np.ndarray:
    twist = np.concatenate(
        [goal.translation - start.translation, start.rotation @ pin.log3(start.rotation.T @ goal.rotation)]
    )
    jac = pin.computeFrameJacobian(arm.model, data, q, arm.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
    return np.linalg.lstsq(jac, twist * fraction_rate, rcond=None)[0]


def straight_line(
    arm: ArmModel,
    q_start: np.ndarray,
    goal: pin.SE3,
    limits: Limits,
    period: float = SAMPLE_PERIOD,
    flying: float = 0.0,
) -> Samples:
    """Move the tool from where it is at `q_start` to `goal` in a straight line, within `limits` (the
    joints') and as fast as `limits.tool` allows where the joints do not bind first. With `flying` > 0
    the line starts at rest but ends still moving, at that share of the fastest speed the line could
    reach (a joint motion takes over from there: `Samples.dq[-1]`)."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, np.asarray(q_start, dtype=float))
    start = data.oMf[arm.tool_frame_id].copy()
    factor = 1.0
    for _ in range(MAX_SLOWDOWNS + 1):
        tool = limits.slowed(factor).tool
        samples = _follow(arm, q_start, start, goal, tool, period, flying_speed(_length(start, goal), tool, flying))
        broken = limit_violations(samples, limits)
        if not broken:
            drift = line_drift(arm, samples, start, goal)
            if drift > MAX_DRIFT:
                raise CartesianError(f"the hand drifts {drift * 1e3:.1f} mm off the line")
            return samples
        ratios = limit_ratios(samples, limits)
        needed = min(1 / ratios["velocity"], ratios["acceleration"] ** -0.5, ratios["jerk"] ** (-1 / 3), 1.0)
        factor *= SLOWDOWN_MARGIN * needed
    raise CartesianError(f"the line breaks the joint limits even at {factor:.3f} of its speed: {broken}")
