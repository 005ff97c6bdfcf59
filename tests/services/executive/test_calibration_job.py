"""The calibration procedure and the drift policy against a scripted cell: a calibration job, its
failures (board seen too rarely, views that disagree, a view out of reach), dry runs, and a sort whose
scans raise a drift alarm (recalibrate and go on, or fail, bounded)."""

from __future__ import annotations

import itertools

import pytest

from schemas.settings import Policy
from services.executive.calibration_job import CalibrationJob
from services.executive.machine import TRANSITIONS
from services.executive.sort_job import SortJob
from tests.services.executive.fake_cell import CAPTURE_S, THICKNESS, UNREADABLE_CHECK, FakeCell, FakeKeeper
from tests.services.executive.test_sort_job import BOOKS, HARD_CASE, SHELF, TARGET, assert_valid_history


def ticking():
    ticks = itertools.count()
    return lambda: float(next(ticks))


def calibration_job(
    cell: FakeCell, keeper: FakeKeeper, views: int = 18, dry_run: bool = False, policy: Policy = Policy()
):
    return CalibrationJob("cal-1", cell, BOOKS, views, dry_run, policy=policy, clock=ticking(), keeper=keeper)


def sort_job(cell: FakeCell, keeper: FakeKeeper, policy: Policy = Policy()) -> SortJob:
    return SortJob("job-1", TARGET, cell, BOOKS, SHELF, policy=policy, clock=ticking(), keeper=keeper)


def test_a_calibration_job_looks_from_every_view_applies_the_result_and_goes_home():
    cell, keeper = FakeCell(list(HARD_CASE)), FakeKeeper()
    job = calibration_job(cell, keeper, views=15)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert record.kind == "calibrate" and record.target == []
    assert cell.calls.count("move_to") == 15 and cell.calls.count("observe_board") == 15
    assert record.scans == 15 and record.capture_s == pytest.approx(15 * CAPTURE_S)  # each frame's robot time
    assert cell.calls[-1] == "home"
    assert len(keeper.applied) == 1 and record.calibration_applied
    calibration = keeper.applied[0][0]
    assert calibration.cell == "cell1" and calibration.job_id == "cal-1" and calibration.views_used == 15
    assert calibration.previous_mount == FakeKeeper().mount()  # what was in force before
    progress = [e.reason for e in job.machine.events if e.kind == "progress"]
    assert len(progress) == 15 and progress[0].startswith("view 1/15") and "24 corners" in progress[0]
    assert [e.kind for e in job.machine.events].count("calibration") == 1
    assert_valid_history(job)


def test_a_dry_run_measures_and_reports_but_applies_nothing():
    cell, keeper = FakeCell(list(HARD_CASE)), FakeKeeper()
    job = calibration_job(cell, keeper, dry_run=True)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert keeper.applied == [] and record.calibration is not None and record.calibration_applied is False
    assert "dry run" in job.machine.events[-1].reason


def test_the_board_seen_in_too_few_views_fails_saying_how_many_and_keeps_the_calibration_in_force():
    cell, keeper = FakeCell(list(HARD_CASE), board_views_seen=5), FakeKeeper()
    record = calibration_job(cell, keeper, views=18, policy=Policy(min_board_views=8)).run()
    assert record.state == "failed"
    assert "found in 5 of 18 views" in record.error and "at least 8" in record.error and "kept" in record.error
    assert keeper.applied == [] and "solve_calibration" not in cell.calls


def test_views_that_disagree_too_much_are_reported_and_not_applied():
    cell, keeper = FakeCell(list(HARD_CASE), board_spread_mm=3.2), FakeKeeper()
    job = calibration_job(cell, keeper, policy=Policy(max_board_spread_mm=1.0))
    record = job.run()
    assert record.state == "failed" and "3.20 mm" in record.error and "not applied" in record.error
    assert keeper.applied == [] and record.calibration is not None and record.calibration_applied is False
    assert any(e.kind == "calibration" and "not applied" in e.reason for e in job.machine.events)


def test_a_view_motion_cannot_reach_is_skipped_and_the_others_still_calibrate():
    cell, keeper = FakeCell(list(HARD_CASE), views_out_of_reach={3}), FakeKeeper()
    job = calibration_job(cell, keeper, views=12)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert cell.calls.count("observe_board") == 11
    assert any("view 4/12" in e.reason and "skipped" in e.reason for e in job.machine.events)


def test_a_calibration_with_a_book_in_the_hand_is_refused():
    cell, keeper = FakeCell(list(HARD_CASE), width=THICKNESS), FakeKeeper()
    record = calibration_job(cell, keeper).run()
    assert record.state == "failed" and "empty hand" in record.error
    assert "move_to" not in cell.calls and keeper.applied == []


def test_a_drift_alarm_at_the_first_scan_recalibrates_and_the_sort_goes_on_from_a_fresh_scan():
    cell = FakeCell(list(HARD_CASE), mount_off=True)
    keeper = FakeKeeper(cell)
    job = sort_job(cell, keeper)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert record.recalibrations == 1 and len(record.drift_alarms) == 1
    assert record.drift_alarms[0].shift_norm_mm == 20.0 and record.max_mount_shift_mm == 20.0
    assert record.initial_shelf == HARD_CASE and record.final_shelf == TARGET
    kinds = [e.kind for e in job.machine.events]
    assert kinds.index("calibration_drift") < kinds.index("calibration") < kinds.index("move")
    # the arm went to the board between the alarm's scan and the fresh one, then picked
    first_view, first_pick = cell.calls.index("calibration_views 18"), cell.calls.index("pick 1")
    assert "scan [0]" in cell.calls[:first_view] and "scan [0]" in cell.calls[first_view:first_pick]
    assert_valid_history(job)


def test_a_mount_that_moves_between_two_moves_is_noticed_in_the_scan_after_the_place():
    cell = FakeCell(list(HARD_CASE))
    keeper = FakeKeeper(cell)

    def bump_after_the_first_move(fake: FakeCell, _scan: int) -> None:
        if fake.places == 1 and not keeper.applied:  # someone knocks the camera once the first book is placed
            fake.mount_off = True

    cell.on_scan = bump_after_the_first_move
    job = sort_job(cell, keeper)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert record.recalibrations == 1 and record.moves_done == 3
    drift = next(e for e in job.machine.events if e.kind == "calibration_drift")
    assert drift.from_phase == "verifying_place" and drift.mount_check.shifted
    assert_valid_history(job)


def test_the_fail_policy_ends_the_job_with_the_measured_shift():
    cell = FakeCell(list(HARD_CASE), mount_off=True)
    record = sort_job(cell, FakeKeeper(cell), Policy(on_drift="fail")).run()
    assert record.state == "failed"
    assert "20.0 mm" in record.error and "drift policy is fail" in record.error
    assert record.recalibrations == 0 and "calibration_views 18" not in cell.calls


def test_a_mount_that_stays_off_after_recalibrating_fails_in_bounded_time():
    cell = FakeCell(list(HARD_CASE), mount_off=True)
    keeper = FakeKeeper()  # applies, but the cell's mount is not put right: it keeps drifting
    record = sort_job(cell, keeper, Policy(max_recalibrations=2)).run()
    assert record.state == "failed" and "still seems off after 2 recalibration(s)" in record.error
    assert record.recalibrations == 2 and len(keeper.applied) == 2 and len(record.drift_alarms) == 3


def test_an_unreadable_shelf_raises_the_alarm_once_then_the_usual_checks_say_what_is_wrong():
    cell = FakeCell(
        list(HARD_CASE), mount_off=True, drift_check=UNREADABLE_CHECK, anomalies=("unknown_occupied at slot 2: ...",)
    )
    keeper = FakeKeeper()  # the calibration finds the mount was right: the shelf is unreadable for another reason
    record = sort_job(cell, keeper, Policy(help_timeout_s=0.05)).run()  # nobody helps: it fails in bounded time
    assert record.recalibrations == 1
    assert record.state == "failed" and "the shelf cannot be read" in record.error and "nobody resumed" in record.error


def test_calibrating_is_reachable_only_where_the_hand_is_empty():
    assert "calibrating" in TRANSITIONS["scanning"] and "calibrating" in TRANSITIONS["verifying_place"]
    for phase in ("moving_to_pick", "grasping", "verifying_grasp", "moving_to_place", "placing"):
        assert "calibrating" not in TRANSITIONS[phase]


def test_a_drift_alarm_a_second_look_does_not_confirm_costs_a_look_not_a_recalibration():
    """A burst of depth noise (a reflection) shifts the books in one scan: the shelf is looked at again,
    the mount is fine there, and the job goes on without moving the arm to the board."""

    def noisy_first_scan(cell: FakeCell, n: int) -> None:
        cell.mount_off = n < 2  # the two captures of the first scan

    cell, keeper = FakeCell(list(HARD_CASE), on_scan=noisy_first_scan), FakeKeeper()
    job = sort_job(cell, keeper)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert record.recalibrations == 0 and keeper.applied == [] and "observe_board" not in cell.calls
    assert record.drift_alarms == []  # an alarm is raised only once a second look agrees
    assert any("looking again before recalibrating" in e.reason for e in job.machine.events)
