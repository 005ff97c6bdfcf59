"""The campaign's pure bookkeeping: trial plans, outcomes, the Wilson interval and the summary."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sonrt_tools.evaluation.campaign import (
    TrialRecord,
    TrialSpec,
    choose_disturbance,
    outcome_of,
    plan_trials,
    robot_time_lost,
    summarize,
    wilson_interval,
)

TARGET = ["R", "G", "B", None, None, None]
SORTED = list(TARGET)


def record(index=0, fault="none", state="succeeded", truth=SORTED, **kwargs) -> TrialRecord:
    defaults = dict(
        initial_truth=["G", "B", None, "R", None, None],
        lower_bound=3,
        first_plan_moves=3,
        moves_done=3,
        move_motion_s=[10.0, 11.0, 12.0],
        robot_motion_s=33.0,
        wall_s=9.0,
    )
    defaults.update(kwargs)
    return TrialRecord(
        spec=TrialSpec(index=index, layout_seed=index, fault=fault),
        target=TARGET,
        job_id=f"job{index}",
        job_state=state,
        final_truth=truth,
        **defaults,
    )


# Wilson ------------------------------------------------------------------------------------------


def test_wilson_interval_matches_published_values():
    # Wilson (1927) / Newcombe (1998) table: 81/263 -> 0.2553..0.3662; 0/10 -> 0..0.2775; 10/10 -> 0.7225..1
    lo, hi = wilson_interval(81, 263)
    assert (round(lo, 4), round(hi, 4)) == (0.2553, 0.3662)
    assert wilson_interval(0, 10)[0] == 0.0 and math.isclose(wilson_interval(0, 10)[1], 0.2775, abs_tol=1e-4)
    assert math.isclose(wilson_interval(10, 10)[0], 0.7225, abs_tol=1e-4) and math.isclose(
        wilson_interval(10, 10)[1], 1.0
    )


def test_the_papers_one_failure_in_ten_is_90_percent_with_a_wide_interval():
    lo, hi = wilson_interval(9, 10)
    assert (round(lo, 3), round(hi, 3)) == (0.596, 0.982)


@given(st.integers(1, 500).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_interval_contains_the_rate_and_stays_in_0_1(case):
    k, n = case
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n + 1e-12 and k / n - 1e-12 <= hi <= 1.0
    assert hi - lo < 1.0


def test_wilson_interval_refuses_impossible_counts():
    with pytest.raises(ValueError):
        wilson_interval(5, 4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


# plans and choices --------------------------------------------------------------------------------


def test_plan_trials_is_reproducible_and_gives_each_fault_its_exact_share():
    specs = plan_trials(100, seed=7, disturb_rate=0.25, slip_rate=0.25)
    assert specs == plan_trials(100, seed=7, disturb_rate=0.25, slip_rate=0.25)
    assert [s.index for s in specs] == list(range(100))
    faults = [s.fault for s in specs]
    assert (faults.count("disturb"), faults.count("slip"), faults.count("none")) == (25, 25, 50)
    assert specs != plan_trials(100, seed=8, disturb_rate=0.25, slip_rate=0.25)


def test_plan_trials_refuses_rates_that_do_not_fit():
    with pytest.raises(ValueError, match="one fault at most"):
        plan_trials(10, 0, disturb_rate=0.6, slip_rate=0.5)
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        plan_trials(10, 0, slip_rate=1.5)
    with pytest.raises(ValueError):
        plan_trials(-1, 0)


def test_a_person_moves_a_book_other_than_the_kept_one_into_an_empty_slot():
    layout = ["G", None, "B", None, None, "R"]
    for seed in range(50):
        src, dst = choose_disturbance(layout, seed, keep=[2])
        assert src in (0, 5) and layout[dst] is None
    assert choose_disturbance(layout, 3, keep=[2]) == choose_disturbance(layout, 3, keep=[2])
    assert choose_disturbance(["R", "G", "B"], 0) is None  # no empty slot
    assert choose_disturbance(["R", None, None], 0, keep=[0]) is None  # only the kept book


# outcomes and the summary ----------------------------------------------------------------------


def test_success_needs_both_the_job_and_the_truth():
    assert outcome_of("succeeded", True) == "success"
    assert outcome_of("succeeded", False) == "silent_failure"
    assert outcome_of("failed", False) == "failure"
    assert outcome_of("failed", True) == "failure"  # a job that gives up on a sorted shelf is no success
    assert outcome_of(None, True) == "failure"


def test_dont_care_target_slots_match_anything():
    r = record(truth=["R", "G", "B", None, "R", None])
    r.target = ["R", "G", "B", None, "*", None]
    assert r.outcome == "success"


def test_summary_counts_outcomes_faults_and_minimum_moves():
    records = [
        record(0),
        record(1, fault="disturb", replans=1, fault_applied=True, moves_done=4, first_plan_moves=3),
        record(
            2,
            fault="slip",
            state="failed",
            truth=["R", None, "B", None, None, None],
            fault_applied=True,
            job_error="book(s) G left the shelf",
            grasp_retries=1,
            recording="recordings/job2.rrd",
        ),
        record(
            3,
            truth=["G", "R", "B", None, None, None],
            arm_contacts=["panda_hand-shelf_board0"],
            max_tracking_error=0.01,
        ),  # silent
        record(4, lower_bound=2, first_plan_moves=3, moves_done=3, paper_greedy_moves=4),
    ]
    s = summarize(records)
    assert s.trials == 5
    assert (s.overall.successes, s.overall.trials) == (3, 5)
    assert s.by_fault["none"].successes == 2 and s.by_fault["none"].trials == 3
    assert s.by_fault["disturb"].successes == 1 and s.by_fault["slip"].successes == 0
    assert s.faults_applied == {"disturb": 1, "slip": 1}
    assert s.silent_failures == 1
    assert s.job_agrees_with_truth == 4
    assert (s.at_minimum, s.with_minimum, s.moves_above_minimum) == (4, 5, 1)
    assert (s.clean_moves_done_at_minimum, s.clean_successes) == (1, 2)  # trial 4 moved 3 for a minimum of 2
    assert (s.paper_greedy_feasible, s.paper_greedy_above_minimum, s.paper_greedy_extra_moves) == (1, 1, 2)
    assert s.replans.total == 1 and s.grasp_retries.total == 1
    assert s.move_motion_s.count == 15 and s.move_motion_s.median == 11.0
    # 33 s over 3 moves in four trials, over 4 moves in trial 1
    assert (
        s.robot_s_per_move.count == 5
        and s.robot_s_per_move.median == 11.0
        and s.robot_s_per_move.mean == (4 * 11.0 + 8.25) / 5
    )
    assert [(f.index, f.outcome) for f in s.failures] == [(2, "failure"), (3, "silent_failure")]
    assert "left the shelf" in s.failures[0].reason and s.failures[0].recording == "recordings/job2.rrd"
    assert s.failures[1].reason.startswith("SILENT")
    assert s.trials_with_contacts == 1 and s.max_tracking_error == 0.01


def test_a_trial_record_round_trips_through_json_with_its_outcome():
    r = record(2, fault="slip", state="failed", truth=["R", None, "B", None, None, None])
    data = r.model_dump(mode="json")
    assert data["outcome"] == "failure" and "failed" in data["reason"]
    assert TrialRecord.model_validate(data) == r


def test_an_empty_campaign_summarizes_to_no_rate():
    s = summarize([])
    assert s.trials == 0 and s.overall.rate is None and s.failures == [] and s.wall_s.median is None


def test_every_fault_kind_gets_its_exact_share_and_unknown_kinds_are_refused():
    specs = plan_trials(
        200, seed=3, disturb_rate=0.1, slip_rate=0.1, anytime=0.1, take=0.1, knock=0.1, drop=0.05, kill=0.05
    )
    counts = {
        f: sum(s.fault == f for s in specs)
        for f in ("none", "disturb", "slip", "anytime", "take", "knock", "drop", "kill")
    }
    assert counts == {
        "none": 80,
        "disturb": 20,
        "slip": 20,
        "anytime": 20,
        "take": 20,
        "knock": 20,
        "drop": 10,
        "kill": 10,
    }
    assert specs == plan_trials(
        200, seed=3, kill=0.05, drop=0.05, knock=0.1, take=0.1, anytime=0.1, slip_rate=0.1, disturb_rate=0.1
    )
    with pytest.raises(ValueError, match="no fault 'flood'"):
        plan_trials(10, 0, flood=0.1)
    with pytest.raises(ValueError, match="add up to 1.2"):
        plan_trials(10, 0, take=0.6, knock=0.6)


def test_robot_time_lost_is_measured_against_clean_trials_of_the_same_minimum():
    records = [
        record(0, lower_bound=2, robot_motion_s=10.0),
        record(1, lower_bound=2, robot_motion_s=12.0),
        record(2, lower_bound=3, robot_motion_s=15.0),
        record(3, fault="take", fault_applied=True, lower_bound=2, robot_motion_s=14.0),
        record(4, fault="take", fault_applied=True, lower_bound=3, robot_motion_s=16.0),
        record(5, fault="take", fault_applied=False, lower_bound=3, robot_motion_s=99.0),  # never struck: left out
        record(6, fault="kill", fault_applied=True, lower_bound=5, robot_motion_s=30.0),  # no clean trial of 5 moves
    ]
    lost = robot_time_lost(records)
    assert set(lost) == {"take"} and lost["take"].count == 2
    assert (lost["take"].median, lost["take"].max) == (2.0, 3.0)  # 14 - 11 and 16 - 15
