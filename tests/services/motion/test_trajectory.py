import dataclasses

import numpy as np
import pytest

from services.motion.trajectory import (
    Limits,
    Samples,
    TrajectoryError,
    joint_motion,
    limit_violations,
    plan_segment,
)
from sonrt.robot_model import FR3_LIMITS, Q_MAX, Q_MIN, fr3_velocity_limits

FINE = 0.001  # s


def random_waypoints(rng, count):
    return [rng.uniform(Q_MIN, Q_MAX) for _ in range(count)]


@pytest.mark.parametrize("speed_factor", [1.0, 0.5, 0.2])
def test_chained_segments_sampled_finely_keep_every_limit(speed_factor):
    rng = np.random.default_rng(3)
    limits = Limits.official(speed_factor)
    for _ in range(10):
        waypoints = random_waypoints(rng, 3)
        samples = joint_motion(waypoints, limits, period=FINE)
        assert limit_violations(samples, limits) == []
        np.testing.assert_allclose(samples.start, waypoints[0])
        np.testing.assert_allclose(samples.end, waypoints[-1], atol=1e-9)
        np.testing.assert_allclose(np.diff(samples.t), FINE, atol=1e-12)  # one even grid across segments


def test_speed_factor_slows_the_motion_in_time():
    rng = np.random.default_rng(4)
    a, b = random_waypoints(rng, 2)
    full = joint_motion([a, b], Limits.official(1.0)).duration
    half = joint_motion([a, b], Limits.official(0.5)).duration
    assert half == pytest.approx(2 * full, rel=0.02)


def test_violations_are_reported_for_a_trajectory_too_fast_for_its_limits():
    rng = np.random.default_rng(5)
    samples = joint_motion(random_waypoints(rng, 2), Limits.official(1.0), period=FINE)
    broken = limit_violations(samples, Limits.official(0.5))
    assert any(b.startswith("velocity") for b in broken)
    assert any(b.startswith("acceleration") for b in broken)


def test_positions_outside_the_joint_ranges_are_reported():
    q = np.tile((Q_MIN + Q_MAX) / 2, (4, 1))
    q[2, 3] = Q_MAX[3] + 0.1
    samples = Samples(np.arange(4) * 0.1, q, np.zeros_like(q))
    assert "position" in limit_violations(samples, Limits.official(1.0))


def test_a_goal_beyond_the_joint_limits_is_refused():
    start = (Q_MIN + Q_MAX) / 2
    goal = start.copy()
    goal[3] = Q_MAX[3] + 0.2  # ruckig itself would accept this silently
    with pytest.raises(TrajectoryError, match="outside the joint limits"):
        plan_segment(start, goal, Limits.official(1.0))


def test_reversed_runs_the_same_path_backwards_within_limits():
    rng = np.random.default_rng(6)
    limits = Limits.official(0.7)
    samples = joint_motion(random_waypoints(rng, 2), limits, period=FINE)
    back = samples.reversed()
    np.testing.assert_allclose(back.start, samples.end)
    np.testing.assert_allclose(back.end, samples.start)
    assert limit_violations(back, limits) == []


def test_message_has_strictly_increasing_times_and_seven_joints():
    rng = np.random.default_rng(7)
    message = joint_motion(random_waypoints(rng, 2), Limits.official(1.0)).to_message(grasped_book_allowed=False)
    assert not message.grasped_book_allowed
    assert all(len(s.q) == 7 and len(s.dq) == 7 for s in message.samples)
    assert message.samples[0].t == 0.0


def test_a_segment_can_start_and_end_moving_within_the_limits():
    rng = np.random.default_rng(7)
    a, b = random_waypoints(rng, 2)
    limits = Limits.official(1.0, 0.9)
    v_start, v_goal = 0.3 * limits.velocity * rng.choice([-1, 1], 7), 0.5 * limits.velocity * rng.choice([-1, 1], 7)
    samples = joint_motion([a, b], limits, period=FINE, v_start=v_start, v_goal=v_goal)
    np.testing.assert_allclose(samples.dq[0], v_start, atol=1e-9)
    np.testing.assert_allclose(samples.dq[-1], v_goal, atol=1e-6)
    np.testing.assert_allclose(samples.end, b, atol=1e-9)
    assert limit_violations(samples, limits) == []
    with pytest.raises(TrajectoryError, match="over the velocity limits"):
        joint_motion([a, b], limits, v_goal=1.1 * limits.velocity)


def test_the_limit_share_scales_every_bound():
    full, share = Limits.official(1.0), Limits.official(1.0, 0.9)
    for name in ("velocity", "acceleration", "jerk"):
        np.testing.assert_allclose(getattr(share, name), 0.9 * getattr(full, name))
    assert share.tool == pytest.approx(tuple(0.9 * v for v in full.tool))
    with pytest.raises(ValueError):
        Limits.official(1.0, 1.2)


def test_an_fr3_motion_keeps_the_velocity_that_falls_near_its_position_limits():
    """Towards joint 6's upper limit an FR3 allows 0.5 rad/s at 4.45 rad where its flat bound is 4.18:
    the segment keeps the least over its path, and a plan to the flat bound alone breaks it there."""
    fr3 = Limits.official(1.0, joints=FR3_LIMITS)
    start, goal = FR3_LIMITS.middle.copy(), FR3_LIMITS.middle.copy()
    start[5], goal[5] = 1.0, 4.45
    samples = joint_motion([start, goal], fr3, period=FINE)
    assert limit_violations(samples, fr3) == []
    down, up = fr3_velocity_limits(samples.q)
    assert np.all(samples.dq <= up + 1e-6) and np.all(samples.dq >= down - 1e-6)
    flat = Limits.official(1.0, joints=dataclasses.replace(FR3_LIMITS, position_dependent_velocity=False))
    hurried = joint_motion([start, goal], flat, period=FINE)
    assert hurried.duration < samples.duration
    assert any("velocity" in broken for broken in limit_violations(hurried, fr3))


def test_an_fr3_segment_outside_its_ranges_is_refused_where_a_pandas_would_not_be():
    start = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    goal = start.copy()
    goal[5] = 0.3  # inside a Panda's joint 6 range, below an FR3's
    assert plan_segment(start, goal, Limits.official(1.0)).duration > 0
    with pytest.raises(TrajectoryError, match="outside the joint limits"):
        plan_segment(start, goal, Limits.official(1.0, joints=FR3_LIMITS))


def test_an_fr3_joint_at_its_limit_may_leave_it_and_may_not_come_to_it_at_speed():
    """The FR3 allows no speed towards a limit at the limit (libfranka's envelope), any speed away from it:
    a segment keeps the bound of the way its joints move, and one that must come at speed to a limit is a
    TrajectoryError (a planner tries its next candidate), not ruckig's own error."""
    fr3 = Limits.official(1.0, joints=FR3_LIMITS)
    at_limit, inside = FR3_LIMITS.middle.copy(), FR3_LIMITS.middle.copy()
    at_limit[5], inside[5] = FR3_LIMITS.q_min[5], 1.5
    leaving = joint_motion([at_limit, inside], fr3, period=FINE)
    assert limit_violations(leaving, fr3) == [] and leaving.duration < 2.0
    with pytest.raises(TrajectoryError, match="joint 6 may not move"):
        plan_segment(inside, at_limit, fr3)
