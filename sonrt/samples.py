"""Joint samples between their times: the arm contract's interpolation (docs/arm-contract.md), one
definition for every arm (sim_arm's servos, the Franka driver's 1 kHz command)."""

from __future__ import annotations

import numpy as np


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
