"""Joint samples as the arm contract takes them (docs/arm-contract.md): what a driver must refuse, and the
interpolation between samples; one definition for every arm (sim_arm, the Franka driver), each with its
own limits (sonrt.robot_model)."""

from __future__ import annotations

import numpy as np

from schemas.arm import JointTrajectory
from sonrt.robot_model import JointLimits

START_TOLERANCE = 0.05  # rad: a trajectory whose first sample is at t=0 starts where the arm is
LIMIT_TOLERANCE = 1e-6  # rad, for limits met exactly by a planner
VELOCITY_TOLERANCE = 1.01  # relative: rounding of a planner that samples at its velocity limit
Names = tuple[str, ...]


class SampleError(ValueError):
    """Samples the contract says a driver must refuse; the message says which and why."""


def checked_samples(
    traj: JointTrajectory, q_now: np.ndarray, limits: JointLimits, names: Names
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The samples' times, positions and velocities (None unless every sample has them), from the arm's
    position `q_now` when the first sample is at t > 0; SampleError for what the contract refuses: a value
    not finite, a position outside the limits, a velocity over them (the samples' own, and between
    samples), a first sample at t = 0 off the arm by more than START_TOLERANCE. `names`: the joints'."""
    times = np.array([s.t for s in traj.samples])
    q = np.array([s.q for s in traj.samples], dtype=float)
    has_dq = all(s.dq is not None for s in traj.samples)
    dq = np.array([s.dq for s in traj.samples], dtype=float) if has_dq else None
    if not np.all(np.isfinite(q)) or (dq is not None and not np.all(np.isfinite(dq))) or not np.all(np.isfinite(times)):
        raise SampleError("trajectory has non-finite values")
    _check_positions(times, q, limits, names)
    if dq is not None:
        _check_sample_velocities(times, q, dq, limits, names)
    if times[0] > 0:  # the arm moves from where it is to the first sample
        times, q = np.concatenate([[0.0], times]), np.vstack([q_now, q])
        dq = np.vstack([np.zeros(len(q_now)), dq]) if dq is not None else None
    else:
        gap = np.abs(q[0] - q_now)
        if gap.max() > START_TOLERANCE:
            j = int(np.argmax(gap))
            raise SampleError(
                f"trajectory starts {gap[j]:.3f} rad from the arm's position at {names[j]} "
                f"(tolerance {START_TOLERANCE}); start at the current state or give the first sample t > 0"
            )
    _check_segment_velocities(times, q, limits, names)
    return times, q, dq


def _check_positions(times: np.ndarray, q: np.ndarray, limits: JointLimits, names: Names) -> None:
    outside = (q < limits.q_min - LIMIT_TOLERANCE) | (q > limits.q_max + LIMIT_TOLERANCE)
    if outside.any():
        i, j = np.argwhere(outside)[0]
        raise SampleError(
            f"sample {i} (t={times[i]:.3f}s): {names[j]} = {q[i, j]:.4f} rad is outside its limits "
            f"[{limits.q_min[j]:.4f}, {limits.q_max[j]:.4f}] ({limits.name})"
        )


def _too_fast(v: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[int, int] | None:
    """The first (sample, joint) whose velocity is outside [low, high] by more than the tolerance."""
    fast = (v < low * VELOCITY_TOLERANCE) | (v > high * VELOCITY_TOLERANCE)
    if not fast.any():
        return None
    i, j = np.argwhere(fast)[0]
    return int(i), int(j)


def _check_sample_velocities(
    times: np.ndarray, q: np.ndarray, dq: np.ndarray, limits: JointLimits, names: Names
) -> None:
    low, high = limits.velocity_bounds(q)
    if (found := _too_fast(dq, low, high)) is not None:
        i, j = found
        raise SampleError(
            f"sample {i} (t={times[i]:.3f}s): {names[j]} velocity {dq[i, j]:.3f} rad/s exceeds its limit "
            f"[{low[i, j]:.3f}, {high[i, j]:.3f}] ({limits.name})"
        )


def _check_segment_velocities(times: np.ndarray, q: np.ndarray, limits: JointLimits, names: Names) -> None:
    if len(times) < 2:
        return
    speed = np.diff(q, axis=0) / np.diff(times)[:, None]
    low_a, high_a = limits.velocity_bounds(q[:-1])
    low_b, high_b = limits.velocity_bounds(q[1:])
    low, high = np.minimum(low_a, low_b), np.maximum(high_a, high_b)  # the segment's most permissive end
    if (found := _too_fast(speed, low, high)) is not None:
        i, j = found
        raise SampleError(
            f"between t={times[i]:.3f}s and t={times[i + 1]:.3f}s {names[j]} moves at {speed[i, j]:.3f} rad/s, "
            f"over its limit [{low[i, j]:.3f}, {high[i, j]:.3f}] ({limits.name})"
        )


def interpolate(
    times: np.ndarray, q: np.ndarray, dq: np.ndarray | None, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (len(t) x joints) at the times `t`: cubic Hermite when the samples carry
    velocities, else linear."""
    if len(times) == 1:
        return np.repeat(q[:1], len(t), axis=0), np.zeros((len(t), q.shape[1]))
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    h = (times[i + 1] - times[i])[:, None]
    s = (t - times[i])[:, None] / h
    q0, q1 = q[i], q[i + 1]
    if dq is None:
        return q0 + s * (q1 - q0), (q1 - q0) / h
    v0, v1 = dq[i] * h, dq[i + 1] * h
    pos = (2 * s**3 - 3 * s**2 + 1) * q0 + (s**3 - 2 * s**2 + s) * v0 + (-2 * s**3 + 3 * s**2) * q1 + (s**3 - s**2) * v1
    vel = (
        (6 * s**2 - 6 * s) * q0 + (3 * s**2 - 4 * s + 1) * v0 + (-6 * s**2 + 6 * s) * q1 + (3 * s**2 - 2 * s) * v1
    ) / h
    return pos, vel
