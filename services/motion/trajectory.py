"""Time-optimal, jerk-limited joint trajectories (ruckig) and their sampled form.

Ruckig's community edition plans one point-to-point motion at a time, so a path through several
configurations is a chain of segments; a segment may start or end moving (a velocity at its ends), which
is how a transfer flies into a straight line instead of stopping before it. It accepts targets beyond the position limits
without a word, so every segment's position extrema are checked here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import DurationDiscretization, InputParameter, Result, Ruckig, Trajectory

from schemas.arm import JointTrajectory, TrajectorySample
from sonrt.robot_model import PANDA_LIMITS, TOOL_LIMITS, JointLimits

SAMPLE_PERIOD = 0.004  # s; 250 Hz, twice the simulator's 2 ms step, small enough for linear interpolation
DOF = 7
# Finite differences of a trajectory sampled exactly at its limits come out a hair above them.
LIMIT_TOLERANCE = 1e-6


class TrajectoryError(Exception):
    """A motion that cannot be timed within the limits (e.g. it would leave the joint ranges)."""


@dataclass(frozen=True)
class Limits:
    """Joint velocity, acceleration and jerk bounds, and the tool's along straight lines (m/s, m/s^2,
    m/s^3); `speed_factor` slows every motion uniformly in time. `joints`: the robot's own limits (the
    position ranges, and an FR3's velocity that falls near them, scaled as `velocity` is)."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    tool: tuple[float, float, float] = TOOL_LIMITS
    joints: JointLimits = PANDA_LIMITS

    @classmethod
    def official(
        cls,
        speed_factor: float = 1.0,
        share: float = 1.0,
        tool: tuple[float, float, float] = TOOL_LIMITS,
        joints: JointLimits = PANDA_LIMITS,
    ) -> Limits:
        """`share` of the robot's joint limits (`joints`: the Panda's or the FR3's) and of the `tool`
        limits (each bound; the rest is margin for the servos), time-scaled by `speed_factor` (velocity x
        f, acceleration x f^2, jerk x f^3), so that a factor of 0.5 runs the same motion at half the speed."""
        if not 0 < speed_factor <= 1:
            raise ValueError(f"speed factor must be in (0, 1], got {speed_factor}")
        if not 0 < share <= 1:
            raise ValueError(f"limit share must be in (0, 1], got {share}")
        if any(not 0 < v <= franka for v, franka in zip(tool, TOOL_LIMITS)):
            raise ValueError(f"tool limits {tool} must be positive and within Franka's {TOOL_LIMITS}")
        scaled = (joints.v_max * share, joints.a_max * share, joints.j_max * share, tuple(v * share for v in tool))
        return cls(*scaled, joints=joints).slowed(speed_factor)

    def slowed(self, factor: float) -> Limits:
        """The same motions run `factor` times as fast (time scaling)."""
        v, a, j = self.tool
        return Limits(
            self.velocity * factor,
            self.acceleration * factor**2,
            self.jerk * factor**3,
            (v * factor, a * factor**2, j * factor**3),
            self.joints,
        )

    def velocity_within(self, q_low: np.ndarray, q_high: np.ndarray, direction: np.ndarray | None = None) -> np.ndarray:
        """The joint speed bound for a motion whose joints stay between `q_low` and `q_high` (each moving in
        its `direction`, if given: JointLimits.speed_within): `velocity`, or less where the robot's own bound
        falls near its position limits (an FR3's)."""
        if not self.joints.position_dependent_velocity:
            return self.velocity
        scale = self.velocity / self.joints.v_max
        return np.minimum(self.velocity, scale * self.joints.speed_within(q_low, q_high, direction))

    def velocity_ratios(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """|dq| over its bound at the positions `q` (... x 7), in the direction it moves."""
        if not self.joints.position_dependent_velocity:
            return np.abs(dq) / self.velocity
        scale = self.velocity / self.joints.v_max
        down, up = self.joints.velocity_bounds(q)
        bound = np.minimum(self.velocity, scale * np.where(dq >= 0, up, -down))
        with np.errstate(divide="ignore", invalid="ignore"):  # a bound of 0 at the limit itself
            return np.where(dq == 0, 0.0, np.abs(dq) / bound)


@dataclass(frozen=True)
class Samples:
    """A trajectory as evenly spaced samples: t (N,), q, dq (N, 7)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def start(self) -> np.ndarray:
        return self.q[0]

    @property
    def end(self) -> np.ndarray:
        return self.q[-1]

    def reversed(self) -> Samples:
        """The same path run backwards (the limits are symmetric; a velocity at one end is at the other)."""
        return Samples(self.duration - self.t[::-1], self.q[::-1].copy(), -self.dq[::-1])

    def then(self, other: Samples) -> Samples:
        """This trajectory followed by `other`, which starts where this one ends."""
        if not np.allclose(self.end, other.start, atol=1e-6):
            raise ValueError("trajectories do not join")
        return Samples(
            np.concatenate([self.t, self.duration + other.t[1:]]),
            np.concatenate([self.q, other.q[1:]]),
            np.concatenate([self.dq, other.dq[1:]]),
        )

    def to_message(self, grasped_book_allowed: bool = True) -> JointTrajectory:
        return JointTrajectory(
            samples=[
                TrajectorySample(t=float(t), q=q.tolist(), dq=dq.tolist()) for t, q, dq in zip(self.t, self.q, self.dq)
            ],
            grasped_book_allowed=grasped_book_allowed,
        )


def stationary(q: np.ndarray) -> Samples:
    return Samples(np.zeros(1), np.asarray(q, dtype=float)[None, :].copy(), np.zeros((1, DOF)))


def concatenate(parts: list[Samples]) -> Samples:
    total = parts[0]
    for part in parts[1:]:
        total = total.then(part)
    return total


def plan_segment(
    q_start: np.ndarray,
    q_goal: np.ndarray,
    limits: Limits,
    period: float = SAMPLE_PERIOD,
    v_start: np.ndarray | None = None,
    v_goal: np.ndarray | None = None,
) -> Trajectory:
    """The time-optimal motion from `q_start` to `q_goal` (at rest at both ends, or with the joint
    velocities `v_start`, `v_goal` there; accelerations zero), all joints synchronized, lasting a whole
    number of sample periods (so that chained segments share one even time grid). Where the robot's
    velocity bound depends on position (an FR3's), the segment keeps the least of it over the box its
    joints move in: that of its ends, or of its overshoot when the first plan goes beyond them."""
    joints = limits.joints
    for name, q in (("start", q_start), ("goal", q_goal)):
        if not joints.within(q, 1e-9):
            raise TrajectoryError(f"{name} configuration {np.round(q, 4).tolist()} is outside the joint limits")
    v_start, v_goal = (np.zeros(DOF) if v is None else np.asarray(v, float) for v in (v_start, v_goal))
    low, high = np.minimum(q_start, q_goal), np.maximum(q_start, q_goal)
    # one way only where neither end's velocity points back: the other way's bound does not apply
    direction = np.sign(q_goal - q_start)
    direction[(direction * v_start < 0) | (direction * v_goal < 0)] = 0
    velocity = limits.velocity_within(low, high, direction)
    trajectory = _ruckig_segment(q_start, q_goal, limits, velocity, period, v_start, v_goal)
    if joints.position_dependent_velocity:
        reach = trajectory.position_extrema
        wider = np.minimum(low, [e.min for e in reach]), np.maximum(high, [e.max for e in reach])
        overshoot = (wider[0] < low) | (wider[1] > high)
        if np.any(overshoot):  # an overshooting joint turns back: both ways' bounds
            direction[overshoot] = 0
            velocity = limits.velocity_within(*wider, direction)
            trajectory = _ruckig_segment(q_start, q_goal, limits, velocity, period, v_start, v_goal)
    for joint, extrema in enumerate(trajectory.position_extrema):
        if extrema.min < joints.q_min[joint] - 1e-9 or extrema.max > joints.q_max[joint] + 1e-9:
            raise TrajectoryError(
                f"joint {joint + 1} would reach [{extrema.min:.4f}, {extrema.max:.4f}], "
                f"outside [{joints.q_min[joint]:.4f}, {joints.q_max[joint]:.4f}]"
            )
    return trajectory


def _ruckig_segment(
    q_start: np.ndarray,
    q_goal: np.ndarray,
    limits: Limits,
    velocity: np.ndarray,
    period: float,
    v_start: np.ndarray,
    v_goal: np.ndarray,
) -> Trajectory:
    stuck = np.flatnonzero((velocity <= 0.0) & (q_goal != q_start))
    if stuck.size:  # an FR3's joint at its position limit: its bound there is 0, ruckig would refuse
        joint = int(stuck[0])
        raise TrajectoryError(
            f"joint {joint + 1} may not move at {q_start[joint]:.4f} to {q_goal[joint]:.4f}: its limit"
        )
    for name, v in (("start", v_start), ("goal", v_goal)):
        if np.any(np.abs(v) > velocity * (1 + LIMIT_TOLERANCE)):
            raise TrajectoryError(f"the {name} velocity {np.round(v, 3).tolist()} is over the velocity limits")
    params = InputParameter(DOF)
    params.current_position = list(map(float, q_start))
    params.current_velocity = list(map(float, v_start))
    params.current_acceleration = [0.0] * DOF
    params.target_position = list(map(float, q_goal))
    params.target_velocity = list(map(float, v_goal))
    params.target_acceleration = [0.0] * DOF
    params.max_velocity = list(map(float, velocity))
    params.max_acceleration = list(map(float, limits.acceleration))
    params.max_jerk = list(map(float, limits.jerk))
    params.duration_discretization = DurationDiscretization.Discrete
    trajectory = Trajectory(DOF)
    result = Ruckig(DOF, period).calculate(params, trajectory)
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(f"ruckig could not plan the segment: {result}")
    return trajectory


def sample_times(duration: float, period: float = SAMPLE_PERIOD) -> np.ndarray:
    """Times 0, period, ... up to `duration` (a whole number of periods), the end included."""
    count = max(1, int(round(duration / period)))
    return np.arange(count + 1) * period


def sample(trajectory: Trajectory, period: float = SAMPLE_PERIOD) -> Samples:
    times = sample_times(trajectory.duration, period)
    states = [trajectory.at_time(float(t)) for t in times]
    return Samples(times, np.array([s[0] for s in states]), np.array([s[1] for s in states]))


def joint_motion(
    waypoints: list[np.ndarray],
    limits: Limits,
    period: float = SAMPLE_PERIOD,
    v_start: np.ndarray | None = None,
    v_goal: np.ndarray | None = None,
) -> Samples:
    """Segments through `waypoints` (the first is the start), at rest at each inner one; the motion
    starts with the joint velocity `v_start` and ends with `v_goal` (default: at rest)."""
    parts = [stationary(waypoints[0])]
    pairs = list(zip(waypoints, waypoints[1:]))
    for k, (a, b) in enumerate(pairs):
        v_a, v_b = v_start if k == 0 else None, v_goal if k == len(pairs) - 1 else None
        if np.allclose(a, b, atol=1e-9) and v_a is None and v_b is None:
            continue  # nowhere to go and nothing moving
        segment = plan_segment(np.asarray(a, float), np.asarray(b, float), limits, period, v_a, v_b)
        parts.append(sample(segment, period))
    total = concatenate(parts)
    if v_start is not None:
        total.dq[0] = v_start
    return total


def limit_ratios(samples: Samples, limits: Limits) -> dict[str, float]:
    """The largest |value| / limit of velocity, acceleration and jerk, by finite differences of the samples."""
    q, t = samples.q, samples.t
    ratios = {"velocity": 0.0, "acceleration": 0.0, "jerk": 0.0}
    if len(t) < 2:
        return ratios
    dt = np.diff(t)[:, None]
    velocity = np.diff(q, axis=0) / dt
    ratios["velocity"] = float(np.max(limits.velocity_ratios((q[1:] + q[:-1]) / 2, velocity)))
    derivative = velocity
    for order, (name, bound) in enumerate((("acceleration", limits.acceleration), ("jerk", limits.jerk)), start=1):
        if len(t) < order + 2:
            break
        derivative = np.diff(derivative, axis=0) / dt[order:]
        ratios[name] = float(np.max(np.abs(derivative) / bound))
    return ratios


def limit_violations(samples: Samples, limits: Limits) -> list[str]:
    """Which limits the sampled trajectory breaks (empty when it keeps them all)."""
    problems = []
    if not limits.joints.within(samples.q, 1e-9):
        problems.append("position")
    for name, worst in limit_ratios(samples, limits).items():
        if worst > 1 + LIMIT_TOLERANCE:
            problems.append(f"{name} ({worst:.3f} x limit)")
    return problems
