"""The driver's pure trajectory code: refusals, the feasible command, the stop ramp and the lag check."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.arm import SETTLE_MAX_S, SETTLED_RAD, JointTrajectory, TrajectorySample
from schemas.settings import MotionSettings
from services.franka.follower import (
    CYCLE_S,
    STOP_SHARE,
    Command,
    Follower,
    Refused,
    brake,
    derivatives,
    plan,
)
from services.motion.trajectory import Limits, joint_motion
from sonrt.robot_model import FR3_LIMITS, FR3_Q_MAX, FR3_V_MAX, PANDA_LIMITS, fr3_velocity_limits

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


def trajectory(*samples: tuple[float, np.ndarray] | tuple[float, np.ndarray, np.ndarray]) -> JointTrajectory:
    return JointTrajectory(
        samples=[TrajectorySample(t=s[0], q=list(s[1]), dq=list(s[2]) if len(s) > 2 else None) for s in samples]
    )


def moved(joint: int, by: float, q: np.ndarray = HOME) -> np.ndarray:
    out = q.copy()
    out[joint] += by
    return out


def test_the_fr3_slows_down_towards_its_position_limits():
    middle = (FR3_LIMITS.q_min + FR3_LIMITS.q_max) / 2
    low, high = fr3_velocity_limits(middle)
    assert np.allclose(high, FR3_V_MAX) and np.allclose(low, -FR3_V_MAX)
    low, high = fr3_velocity_limits(HOME)
    assert low[5] > -FR3_V_MAX[5] and high[5] == FR3_V_MAX[5]  # joint 6 at 1.571 is 1 rad above its lower limit
    near_top = HOME.copy()
    near_top[0] = 2.70
    low, high = fr3_velocity_limits(near_top)
    assert 0 < high[0] < 0.6 and low[0] == -FR3_V_MAX[0]  # towards the limit slow, away from it not
    at_top = HOME.copy()
    at_top[0] = 2.76
    assert fr3_velocity_limits(at_top)[1][0] == 0.0


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda: trajectory((0.0, moved(0, 0.2))), "starts 0.200 rad from the arm's position at joint 1"),
        (lambda: trajectory((1.0, moved(5, -1.2))), r"joint 6 = 0.3710 rad is outside its limits \[0.5445"),
        (lambda: trajectory((0.0, HOME), (0.01, moved(0, 0.1))), "joint 1 moves at 10.000 rad/s, over its limit"),
        (lambda: trajectory((1.0, HOME, np.full(7, 3.0))), "joint 1 velocity 3.000 rad/s exceeds its limit"),
        (
            lambda: JointTrajectory.model_construct(
                samples=[TrajectorySample.model_construct(t=1.0, q=moved(0, float("nan")).tolist(), dq=None)]
            ),
            "non-finite",
        ),
    ],
    ids=[
        "far-from-the-arm",
        "outside-the-fr3-limits",
        "too-fast-between-samples",
        "too-fast-sample",
        "non-finite",
    ],
)
def test_a_trajectory_the_contract_refuses_is_refused_with_the_reason(make, words):
    with pytest.raises(Refused, match=words):
        plan(make(), HOME, FR3_LIMITS)


def test_a_command_faster_than_the_fr3_allows_near_its_limit_is_refused():
    near = moved(0, 2.6)  # 0.14 rad below joint 1's limit: it may move towards it at 0.048 rad/s there
    with pytest.raises(Refused, match=r"joint 1 would move at 0.07\d rad/s, over its limit \[-2.620, 0.0"):
        plan(trajectory((2.0, moved(0, 0.14, near))), near, FR3_LIMITS)
    assert plan(trajectory((2.0, moved(0, -0.14, near))), near, FR3_LIMITS).q.shape[0] > 2000  # away from it


def test_joint_6_at_0_4_is_within_the_pandas_limits_but_not_the_fr3s():
    traj = trajectory((2.0, moved(5, -1.17)))
    assert plan(traj, HOME, PANDA_LIMITS).q.shape[1] == 7
    with pytest.raises(Refused, match="FR3"):
        plan(traj, HOME, FR3_LIMITS)


def test_a_trajectory_the_arm_cannot_accelerate_for_is_refused():
    with pytest.raises(Refused, match="rad/s\\^2 .* plan the trajectory to these limits"):
        plan(trajectory((0.0, HOME), (0.2, moved(0, 0.4)), (0.4, HOME)), HOME, FR3_LIMITS)


def assert_within_the_limits(q: np.ndarray) -> None:
    _v, a, j = derivatives(q)
    v = np.diff(q, axis=0) / CYCLE_S
    low, high = fr3_velocity_limits(q[1:])
    assert np.all(v >= low * 1.01 - 1e-9) and np.all(v <= high * 1.01 + 1e-9)
    assert np.all(np.abs(a) <= FR3_LIMITS.a_max + 1e-6), np.abs(a).max()
    assert np.all(np.abs(j) <= FR3_LIMITS.j_max + 1e-3), np.abs(j).max()


def test_linear_samples_become_a_command_within_the_acceleration_and_jerk_limits():
    start = moved(2, 0.03)  # within the start tolerance of the arm, which is at HOME
    checked = plan(trajectory((0.0, start), (2.0, moved(0, 0.08, start))), HOME, FR3_LIMITS)
    assert_within_the_limits(checked.q)
    assert np.array_equal(checked.q[0], HOME)  # the first command is where the arm is, the first sample 0.03 off
    assert np.allclose(checked.q[-1], moved(0, 0.08, start), atol=1e-12)  # it ends on the last sample
    assert checked.smoothing_s > 0


def test_smooth_samples_with_velocities_are_followed_as_they_are():
    t = np.linspace(0.0, 2.0, 41)
    s = (10 * (t / 2) ** 3 - 15 * (t / 2) ** 4 + 6 * (t / 2) ** 5)[:, None]  # a quintic from rest to rest
    ds = ((30 * (t / 2) ** 2 - 60 * (t / 2) ** 3 + 30 * (t / 2) ** 4) / 2)[:, None]
    goal = moved(3, 0.2) - HOME
    traj = trajectory(*[(ti, HOME + si * goal, di * goal) for ti, si, di in zip(t, s, ds)])
    checked = plan(traj, HOME, FR3_LIMITS)
    assert checked.smoothing_s == 0
    assert np.allclose(checked.q[::50], HOME + s * goal, atol=1e-9)  # every sample, at its time
    assert_within_the_limits(checked.q)


def test_the_stop_ramp_brings_every_joint_to_rest_without_a_jerk_over_the_limit():
    cmd = Command(
        q=HOME.copy(), v=np.array([0.5, -0.3, 0.0, 0.2, 1.0, -1.0, 0.05]), a=np.array([2.0, 0, 0, -1, 0, 0, 0])
    )
    qs, vs = [cmd.q], [cmd.v]
    for _ in range(2000):
        cmd = brake(cmd, FR3_LIMITS)
        qs.append(cmd.q)
        vs.append(cmd.v)
        if cmd.at_rest:
            break
    assert cmd.at_rest
    v = np.array(vs)
    a = np.diff(v, axis=0) / CYCLE_S
    jerk = np.diff(a, axis=0) / CYCLE_S
    assert np.all(np.abs(a) <= FR3_LIMITS.a_max * STOP_SHARE + 1e-6)
    assert np.all(np.abs(jerk[1:]) <= FR3_LIMITS.j_max + 1e-3)
    assert np.all(v * np.sign(v[0]) >= -1e-12)  # no joint turns back


def run(follower: Follower, measured=lambda cmd: cmd, stop_at: float | None = None) -> list[np.ndarray]:
    sent = [follower.cmd.q]  # where the arm is at rest before the first command
    q_measured = follower.cmd.q
    dq_measured = np.zeros_like(q_measured)
    for _ in range(20000):
        if stop_at is not None and follower.t >= stop_at:
            follower.request_stop("a test")
        q, last = follower.step(CYCLE_S, q_measured, dq_measured)
        sent.append(q)
        q_now = measured(q)
        q_measured, dq_measured = q_now, (q_now - q_measured) / CYCLE_S
        if last:
            return sent
    raise AssertionError("the follower never finished")


def test_a_stop_request_ends_the_trajectory_part_way_at_rest():
    checked = plan(trajectory((2.0, moved(0, 0.2))), HOME, FR3_LIMITS)
    follower = Follower(checked, HOME, FR3_LIMITS)
    sent = np.array(run(follower, stop_at=1.0))
    outcome = follower.outcome
    assert outcome is not None and not outcome.ok and outcome.stopped and "on request" in str(outcome.error)
    assert 0.01 < sent[-1][0] - HOME[0] < 0.19  # part-way
    assert np.allclose(sent[-1], sent[-2], atol=1e-9)  # at rest
    assert_within_the_limits(sent)


def test_a_joint_that_lags_its_command_stops_the_arm_by_the_reflex():
    checked = plan(trajectory((2.0, moved(3, -0.3))), HOME, FR3_LIMITS)
    follower = Follower(checked, HOME, FR3_LIMITS, lag_limit=0.02)
    blocked = HOME[3] - 0.05  # joint 4 meets something here
    run(follower, measured=lambda q: np.where(np.arange(7) == 3, np.maximum(q, blocked), q))
    outcome = follower.outcome
    assert outcome is not None and outcome.stopped and "collision reflex" in str(outcome.error)
    assert "joint 4 lagged its command" in str(outcome.error)


def test_a_trajectory_that_is_followed_ends_ok_on_its_last_sample():
    goal = moved(6, 0.1)
    checked = plan(trajectory((1.0, goal)), HOME, FR3_LIMITS)
    follower = Follower(checked, HOME, FR3_LIMITS)
    sent = run(follower)
    assert follower.outcome is not None and follower.outcome.ok and follower.outcome.error is None
    assert np.allclose(sent[-1], goal) and follower.outcome.duration_s >= 1.0


def test_the_fr3_limits_sit_beside_the_pandas():
    assert FR3_Q_MAX[5] > PANDA_LIMITS.q_max[5] and FR3_LIMITS.q_min[5] > PANDA_LIMITS.q_min[5]


def test_the_last_sample_is_held_until_a_lagging_arm_has_settled_on_it():
    goal = moved(0, 0.3)
    checked = plan(trajectory((1.0, goal)), HOME, FR3_LIMITS)
    follower = Follower(checked, HOME, FR3_LIMITS, lag_limit=0.5)
    arm = [HOME.copy()]

    def lagging(q):  # a servo with a 0.1 s time constant, as franky-sim's
        arm[0] = arm[0] + (q - arm[0]) * CYCLE_S / 0.1
        return arm[0]

    sent = run(follower, measured=lagging)
    assert follower.outcome is not None and follower.outcome.ok
    assert np.allclose(sent[-1], goal) and np.max(np.abs(arm[0] - goal)) <= SETTLED_RAD + 1e-3
    assert checked.duration_s + 0.1 < follower.outcome.duration_s < checked.duration_s + SETTLE_MAX_S


def test_an_arm_that_never_settles_is_waited_for_at_most_settle_max_s():
    goal = moved(0, 0.1)
    checked = plan(trajectory((1.0, goal)), HOME, FR3_LIMITS)
    follower = Follower(checked, HOME, FR3_LIMITS)
    run(follower, measured=lambda q: q - 0.01)  # 10 mrad short, inside the lag limit, for ever
    assert follower.outcome is not None and follower.outcome.ok
    assert follower.outcome.duration_s == pytest.approx(checked.duration_s + SETTLE_MAX_S, abs=2 * CYCLE_S)


def test_a_plan_at_motions_share_of_the_fr3s_limits_is_followed_not_refused():
    """The driver's margin sits above motion's limit_share: a full-speed plan is followed, at most a few
    cycles of smoothing at the corners its 4 ms samples leave (at a margin of 0.9 it was refused)."""
    limits = Limits.official(1.0, MotionSettings.model_construct().limit_share, joints=FR3_LIMITS)
    planned = joint_motion([HOME, moved(0, 1.0, moved(3, 0.5)), HOME], limits)
    checked = plan(planned.to_message(), HOME, FR3_LIMITS)
    assert checked.smoothing_s <= 0.01
    assert_within_the_limits(checked.q)
