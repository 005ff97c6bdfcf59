"""The arm's state at a frame's stamp: interpolated between the states around it, in the host clock."""

import threading

import pytest

from schemas.arm import ArmState
from services.perception.arm_match import MAX_GAP_S, ArmHistory, NoMatch


def state(t: float, q0: float, offset: float = 0.0) -> ArmState:
    return ArmState(q=[q0] + [0.0] * 6, dq=[0.0] * 7, gripper_width=0.08, sim_time=t, host_offset=offset)


def test_a_stamp_between_two_states_gets_their_interpolation_and_the_match_error():
    history = ArmHistory()
    for k in range(5):
        history.add(state(0.01 * k, 0.1 * k))
    match = history.match(0.025)
    assert match.q[0] == pytest.approx(0.25) and match.gap_s == pytest.approx(0.01)
    assert match.moved_rad == pytest.approx(0.1)  # how far the arm went between them: the error's bound
    assert history.match(0.02).q[0] == pytest.approx(0.2)  # on a state: that state


def test_the_joint_velocities_are_interpolated_with_the_positions():
    history = ArmHistory()
    for k in range(3):
        history.add(ArmState(q=[0.1 * k] + [0.0] * 6, dq=[1.0 * k] + [0.5] * 6, gripper_width=0.08, sim_time=0.01 * k))
    match = history.match(0.015)
    assert match.dq == pytest.approx([1.5] + [0.5] * 6)


def test_a_real_arms_states_are_placed_in_the_host_clock_by_their_offset():
    history = ArmHistory()
    for k in range(5):  # a controller clock 1700000000 s behind the host's
        history.add(state(0.01 * k, 0.1 * k, offset=1_700_000_000.0))
    assert history.match(1_700_000_000.035).q[0] == pytest.approx(0.35, abs=1e-4)  # host time: 0.2 us steps
    with pytest.raises(NoMatch, match="before the oldest arm state"):
        history.match(0.035)  # a stamp in the controller's clock matches nothing in the host's


def test_states_that_arrive_out_of_order_are_kept_in_time_order():
    history = ArmHistory()
    for t in (0.0, 0.02, 0.01, 0.03):
        history.add(state(t, t * 10))
    assert history.match(0.015).q[0] == pytest.approx(0.15)


def test_no_state_before_or_after_or_a_gap_in_the_stream_is_no_match_with_the_reason():
    history = ArmHistory(kept=3)
    with pytest.raises(NoMatch, match="no arm state has arrived"):
        history.match(0.0)
    for t in (0.0, 0.01, 2.0, 2.01):
        history.add(state(t, t))
    with pytest.raises(NoMatch, match="before the oldest"):
        history.match(0.005)  # 0.0 is gone: the latest 3 are kept
    history.add(state(1.5, 1.5))  # 0.01 goes
    with pytest.raises(NoMatch, match=f"apart \\(at most {MAX_GAP_S:g}\\) and 0.5000 rad different"):
        history.match(1.8)
    history.add(state(3.0, 2.01))  # a gap across which the arm stood still: matched
    assert history.match(2.5).q[0] == pytest.approx(2.01)


def test_a_match_waits_for_the_first_state_after_the_stamp():
    history = ArmHistory()
    history.add(state(0.0, 0.0))
    later = threading.Timer(0.05, lambda: history.add(state(0.01, 1.0)))
    later.start()
    try:
        assert history.match(0.005, wait_s=5.0).q[0] == pytest.approx(0.5)
    finally:
        later.cancel()
    with pytest.raises(NoMatch, match="no arm state after"):
        history.match(0.02, wait_s=0.0)


def test_a_state_stamped_far_ahead_pushes_no_true_one_out():
    history = ArmHistory(kept=100)
    history.add(state(1e12, 9.0))  # a faulty publisher's
    history.add(state(1e308, 9.0, offset=1e308))  # whose host time is not finite: ignored
    for k in range(50):
        history.add(state(0.01 * k, 0.1 * k))
    assert history.match(0.105).q[0] == pytest.approx(1.05)
