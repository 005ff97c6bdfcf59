"""The job state machine's transition table and its events."""

from __future__ import annotations

import pytest

from services.executive.machine import (
    ACTIVE_PHASES,
    CALIBRATION_TRANSITIONS,
    PHASES,
    TRANSITIONS,
    IllegalTransition,
    JobMachine,
    state_of,
)


def test_every_phase_is_reachable_from_queued_and_every_active_phase_can_end():
    reached, frontier = {"queued"}, ["queued"]
    while frontier:
        for nxt in TRANSITIONS[frontier.pop()]:
            if nxt not in reached:
                reached.add(nxt)
                frontier.append(nxt)
    assert reached == set(PHASES) - {"interrupted"}  # the job store marks a job interrupted, not the job
    for phase in ACTIVE_PHASES:
        assert {"failed", "cancelled"} <= TRANSITIONS[phase]


def test_a_sort_may_wait_for_a_person_anywhere_and_goes_on_only_from_a_scan():
    for phase in ACTIVE_PHASES - {"needs_help", "paused"}:
        assert "needs_help" in TRANSITIONS[phase], phase
    assert TRANSITIONS["needs_help"] == {"scanning", "failed", "cancelled"}
    assert "needs_help" not in TRANSITIONS["paused"]  # a pause resumes where the job was, not into a wait
    assert all("needs_help" not in steps for steps in CALIBRATION_TRANSITIONS.values())


def test_an_interrupted_job_runs_on_from_the_hand_or_a_scan_numbering_its_events_on():
    assert TRANSITIONS["interrupted"] == {"verifying_grasp", "scanning", "failed", "cancelled"}
    seen = []
    machine = JobMachine("j", seen.append, clock=lambda: 1.0, resumed_from=("interrupted", 17))
    assert machine.first_seq == 17 and "placing" not in machine.transitions[machine.phase]
    machine.go("verifying_grasp", "does the hand hold a book?")
    assert [(e.seq, e.from_phase) for e in seen] == [(17, "interrupted")]
    assert machine.events_after(16) == seen and machine.events_after(17) == []


def test_terminal_phases_have_no_way_out():
    for phase in ("succeeded", "failed", "cancelled"):
        assert TRANSITIONS[phase] == frozenset()
    assert CALIBRATION_TRANSITIONS["interrupted"] == frozenset()  # a calibration is started again, not resumed


def test_success_only_through_final_verification():
    assert [p for p in PHASES if "succeeded" in TRANSITIONS[p]] == ["final_verification"]


def test_a_calibration_job_only_calibrates_and_succeeds_from_there():
    reachable = {p for p, steps in CALIBRATION_TRANSITIONS.items() if steps} | {
        s for steps in CALIBRATION_TRANSITIONS.values() for s in steps
    }
    assert reachable == {"queued", "calibrating", "paused", "succeeded", "failed", "cancelled"}
    assert [p for p in PHASES if "succeeded" in CALIBRATION_TRANSITIONS[p]] == ["calibrating"]
    assert CALIBRATION_TRANSITIONS["paused"] == {"calibrating", "failed", "cancelled"}


def test_transitions_emit_numbered_events_and_illegal_ones_raise():
    seen = []
    machine = JobMachine("j", seen.append, clock=lambda: 42.0)
    machine.go("scanning", "start")
    with pytest.raises(IllegalTransition, match="scanning -> placing"):
        machine.go("placing", "skipping ahead")
    machine.go("failed", "camera gone")
    assert [(e.seq, e.from_phase, e.to_phase, e.state, e.time) for e in seen] == [
        (0, "queued", "scanning", "running", 42.0),
        (1, "scanning", "failed", "failed", 42.0),
    ]
    assert machine.events == seen and machine.finished


def test_coarse_states():
    assert state_of("queued") == "queued"
    assert state_of("grasping") == state_of("paused") == "running"
    assert state_of("cancelled") == "cancelled"
    assert state_of("needs_help") == "needs_help" and state_of("interrupted") == "interrupted"
