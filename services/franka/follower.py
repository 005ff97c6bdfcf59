"""The driver's pure trajectory code: the contract's refusals, the samples interpolated at controller time,
the command made feasible for the arm's acceleration and jerk limits before it starts, the jerk-limited stop ramp and
the lag check. No libfranka and no bus here: services/franka/loop.py runs it once per 1 kHz cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from schemas.arm import SETTLE_MAX_S, SETTLED_RAD, SETTLED_SPEED, JointTrajectory
from sonrt.robot_model import JointLimits
from sonrt.samples import SampleError, checked_samples, interpolate

CYCLE_S = 0.001  # libfranka's control period
LAG_LIMIT = 0.02  # rad: the contract's collision reflex (a joint lags its command by more)
# The command stays this far inside the acceleration and jerk limits, so that libfranka's finite
# differences of it (and their rounding) never see a limit reached. Above motion's limit_share (0.95),
# so that its plans pass unchanged: at 0.9, every full-speed plan's sustained 0.95 was refused (a moving
# average cuts corners, not a long acceleration).
COMMAND_MARGIN = 0.97
VELOCITY_MARGIN = 0.01  # rad/s: the command's velocity stays this far inside the limit (libfranka's own: 0.001)
STOP_SHARE = 0.5  # the stop ramp brakes at this share of the acceleration and jerk limits
REST_SPEED = 1e-9  # rad/s: the command has come to rest
# After the last sample the command holds it until the arm has settled (the contract's: SETTLED_RAD of
# it and slower than SETTLED_SPEED, each joint), for at most SETTLE_MAX_S, so that the reply's final_q is
# where the trajectory ends and the next one starts from there (a servo that lags, franky-sim's by ~0.1 s
# of motion, is otherwise a whole lag away: the next trajectory's start blend from 5 mrad off added
# 0.3 rad/s^2 to a plan at 0.95 of the limits, over COMMAND_MARGIN).


class Refused(ValueError):
    """A trajectory the driver must refuse (docs/arm-contract.md): the arm does not move."""


@dataclass(frozen=True)
class Plan:
    """The checked trajectory as the command it becomes: `q[k]` at t = k * CYCLE_S, from rest to rest."""

    q: np.ndarray
    smoothing_s: float = 0.0  # how long the moving averages that made it feasible are (0: none needed)

    @property
    def duration_s(self) -> float:
        return (len(self.q) - 1) * CYCLE_S

    def at(self, t: float) -> np.ndarray:
        """The desired position at controller time `t` from the start (the last sample's after the end)."""
        return self.q[min(int(round(t / CYCLE_S)), len(self.q) - 1)]


def _name(j: int) -> str:
    return f"joint {j + 1}"


def plan(traj: JointTrajectory, q_now: np.ndarray, limits: JointLimits) -> Plan:
    """The trajectory checked against the contract and `limits`, and sampled per cycle; Refused otherwise."""
    try:
        times, q, dq = checked_samples(traj, q_now, limits, tuple(_name(j) for j in range(7)))
    except SampleError as exc:
        raise Refused(str(exc)) from exc
    t = np.arange(int(np.ceil(times[-1] / CYCLE_S - 1e-9)) + 1) * CYCLE_S
    q_des, _dq = interpolate(times, q, dq, np.minimum(t, times[-1]))
    return feasible(_from_the_arm(q_des, q_now), limits)


START_BLEND_S = 0.3  # a first sample off the arm's position (up to START_TOLERANCE) is blended in over this


def _from_the_arm(q: np.ndarray, q_now: np.ndarray) -> np.ndarray:
    """The command starts where the arm is (libfranka: start_pose_invalid otherwise): the offset of the
    first sample fades out along a quintic from rest over START_BLEND_S (0.05 rad: 3.2 rad/s^2 at most)."""
    offset = q_now - q[0]
    if not offset.any():
        return q
    n = int(round(START_BLEND_S / CYCLE_S))
    if len(q) <= n:
        q = np.vstack([q, np.repeat(q[-1:], n + 1 - len(q), axis=0)])
    s = np.minimum(np.arange(len(q)) / n, 1.0)[:, None]
    fade = 1 - (10 * s**3 - 15 * s**4 + 6 * s**5)
    q = q + fade * offset
    q[0] = q_now
    return q


def derivatives(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity, acceleration and jerk of a per-cycle command that starts and ends at rest (finite
    differences, as libfranka computes them)."""
    padded = np.vstack([q[:1], q[:1], q[:1], q, q[-1:], q[-1:], q[-1:]])
    v = np.diff(padded, axis=0) / CYCLE_S
    a = np.diff(v, axis=0) / CYCLE_S
    return v, a, np.diff(a, axis=0) / CYCLE_S


def moving_average(q: np.ndarray, n: int) -> np.ndarray:
    """The causal mean of the last `n` commands, held at the ends: n - 1 cycles longer, from rest to rest.
    It bounds the acceleration by the largest velocity step / (n * CYCLE_S) and keeps every position
    within the hull of its neighbours (so within the limits)."""
    padded = np.vstack([np.repeat(q[:1], n - 1, axis=0), q, np.repeat(q[-1:], n - 1, axis=0)])
    sums = np.cumsum(np.vstack([np.zeros((1, q.shape[1])), padded]), axis=0)
    return (sums[n:] - sums[:-n]) / n


# cycles: the longest moving average a plan may get (0.1 s: it cuts a corner between samples moving at
# 0.5 rad/s by about 6 mrad); a trajectory that needs more is refused, not bent further.
MAX_WINDOW = 100


def feasible(q: np.ndarray, limits: JointLimits) -> Plan:
    """The per-cycle command within the acceleration and jerk limits (inside COMMAND_MARGIN): moving
    averages smooth the corners of linear interpolation and the start from the arm's position; a
    trajectory that is too quick over more than a corner is refused."""
    a_max, j_max = limits.a_max * COMMAND_MARGIN, limits.j_max * COMMAND_MARGIN
    smoothing = 0
    for _ in range(8):
        _v, a, j = derivatives(q)
        over_a, over_j = float(np.max(np.abs(a) / a_max)), float(np.max(np.abs(j) / j_max))
        if over_a <= 1.0 and over_j <= 1.0:
            _check_command_velocity(q, limits)
            return Plan(q=q, smoothing_s=smoothing * CYCLE_S)
        n = int(np.ceil((over_a if over_a > 1.0 else over_j) * 1.05)) + 1  # the acceleration first
        if smoothing + n > MAX_WINDOW:
            break
        q, smoothing = moving_average(q, n), smoothing + n - 1
    _v, a, j = derivatives(q)
    k, jo = (int(i) for i in np.unravel_index(int(np.argmax(np.abs(a) / a_max)), a.shape))
    raise Refused(
        f"{_name(jo)} would need {abs(a[k, jo]):.1f} rad/s^2 around t={k * CYCLE_S:.3f}s, over the driver's "
        f"{COMMAND_MARGIN:g} of its limit {limits.a_max[jo]:g} rad/s^2 ({limits.name}): plan the trajectory to these limits"
    )


def _check_command_velocity(q: np.ndarray, limits: JointLimits) -> None:
    """Every cycle's velocity within the arm's limit at its position, VELOCITY_MARGIN inside it (the
    contract's 1% of tolerance on samples is no tolerance of the robot's)."""
    v = np.diff(q, axis=0) / CYCLE_S
    low, high = limits.velocity_bounds(q[1:])
    fast = (v < low + VELOCITY_MARGIN) & (v < 0) | (v > high - VELOCITY_MARGIN) & (v > 0)
    if fast.any():
        k, j = (int(i) for i in np.argwhere(fast)[0])
        raise Refused(
            f"at t={(k + 1) * CYCLE_S:.3f}s {_name(j)} would move at {v[k, j]:.3f} rad/s, over its limit "
            f"[{low[k, j]:.3f}, {high[k, j]:.3f}] at {q[k + 1, j]:.3f} rad ({limits.name})"
        )


@dataclass
class Command:
    """The commanded motion: position, velocity and acceleration of the last command sent."""

    q: np.ndarray
    v: np.ndarray = field(default_factory=lambda: np.zeros(7))
    a: np.ndarray = field(default_factory=lambda: np.zeros(7))

    @property
    def at_rest(self) -> bool:
        return bool(np.all(np.abs(self.v) <= REST_SPEED) and np.all(np.abs(self.a) <= REST_SPEED))


def brake(cmd: Command, limits: JointLimits) -> Command:
    """One cycle of the stop ramp: every joint's velocity to zero with its acceleration ramped at a bounded
    jerk (never a step), braking no harder than STOP_SHARE of the limits."""
    a_stop, j_stop = limits.a_max * STOP_SHARE, limits.j_max * STOP_SHARE
    # the deceleration that, relaxed at j_stop, reaches zero just as the velocity does: |v| = a^2 / (2 j)
    a_target = -np.sign(cmd.v) * np.minimum(a_stop, np.sqrt(2.0 * j_stop * np.abs(cmd.v)))
    a = cmd.a + np.clip(a_target - cmd.a, -j_stop * CYCLE_S, j_stop * CYCLE_S)
    v = cmd.v + a * CYCLE_S
    crossed = (np.sign(v) != np.sign(cmd.v)) | (np.abs(v) <= REST_SPEED)
    v = np.where(crossed, 0.0, v)
    a = np.where(crossed, 0.0, a)
    return Command(q=cmd.q + v * CYCLE_S, v=v, a=a)


def lagging_joint(commanded: np.ndarray, measured: np.ndarray, limit: float = LAG_LIMIT) -> int | None:
    """The joint that lags its command by more than `limit` (the most), or None."""
    lag = np.abs(commanded - measured)
    j = int(np.argmax(lag))
    return j if lag[j] > limit else None


@dataclass
class Outcome:
    ok: bool
    stopped: bool
    error: str | None
    duration_s: float
    max_tracking_error: float
    contacts: dict[str, float] = field(default_factory=dict)  # part of the robot -> controller time first seen


class Follower:
    """One trajectory, cycle by cycle: `step(dt, q_measured)` gives the next command and whether it is the
    last one. A stop request, or a joint that lags, switches to the stop ramp; `outcome` is set with the
    last command."""

    def __init__(self, plan: Plan, q_start: np.ndarray, limits: JointLimits, lag_limit: float = LAG_LIMIT):
        self.plan, self.limits, self.lag_limit = plan, limits, lag_limit
        self.cmd = Command(q=np.array(q_start, dtype=float))
        self.t = 0.0
        self.error = 0.0  # this cycle's: the largest joint's |command - measured| [rad]
        self.max_error = 0.0
        self.stop_reason: str | None = None
        self.outcome: Outcome | None = None

    def request_stop(self, reason: str) -> None:
        if self.stop_reason is None:
            self.stop_reason = f"stopped on request at t={self.t:.2f}s: {reason}"

    def step(self, dt: float, q_measured: np.ndarray, dq_measured: np.ndarray) -> tuple[np.ndarray, bool]:
        """The command for this cycle, `dt` of controller time after the last, and whether it is the last."""
        self.t += dt
        error = np.abs(self.cmd.q - q_measured)
        self.error = float(error.max())
        self.max_error = max(self.max_error, self.error)
        joint = lagging_joint(self.cmd.q, q_measured, self.lag_limit)
        if joint is not None and self.stop_reason is None:
            self.stop_reason = (
                f"stopped by the collision reflex at t={self.t:.2f}s: {_name(joint)} lagged its command by "
                f"{error[joint]:.3f} rad (limit {self.lag_limit:g})"
            )
        if self.stop_reason is not None:
            self.cmd = brake(self.cmd, self.limits)
            if self.cmd.at_rest:
                self.outcome = Outcome(False, True, self.stop_reason, self.t, self.max_error)
        else:
            q = self.plan.at(self.t)  # feasible by construction (`feasible`): sent as it is
            v = (q - self.cmd.q) / CYCLE_S
            self.cmd = Command(q=q, v=v, a=(v - self.cmd.v) / CYCLE_S)
            if self.t >= self.plan.duration_s - 1e-9:  # the plan ends at rest: held while the arm settles
                self.cmd = Command(q=q)
                near = float(np.max(np.abs(q - q_measured))) <= SETTLED_RAD
                settled = near and float(np.max(np.abs(dq_measured))) <= SETTLED_SPEED
                if settled or self.t >= self.plan.duration_s + SETTLE_MAX_S - 1e-9:  # the last (motion_finished)
                    self.outcome = Outcome(True, False, None, self.t, self.max_error)
        return self.cmd.q.copy(), self.outcome is not None

    def fail(self, reason: str) -> Outcome:
        """The robot ended the motion itself (a reflex, a lost connection)."""
        self.outcome = Outcome(False, True, reason, self.t, self.max_error)
        return self.outcome
