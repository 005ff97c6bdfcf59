"""The sort procedure against a scripted cell: normal sorts, grasp retries, drops, disturbances,
cancellation and lost dependencies."""

from __future__ import annotations

import itertools

import pytest

from schemas.config import BookConfig
from schemas.settings import Policy
from schemas.sorter import apply_move, matches_target
from services.executive.cell import Plan, StepFailed
from services.executive.sort_job import SortJob
from sonrt.config import load_cell_config
from tests.services.executive.fake_cell import BOOK_SIZE, CAPTURE_S, FakeCell, greedy_plan, slot_center

BOOKS = [BookConfig(id=f"book_{c.lower()}", cls=c, size=BOOK_SIZE) for c in "RGB"]
SHELF = load_cell_config().shelf
TARGET = ["R", "G", "B", None, None, None]
HARD_CASE = ["G", "B", None, "R", None, None]  # the paper's hard case


def make_job(cell: FakeCell, target=TARGET, policy: Policy = Policy(), listener=None) -> SortJob:
    ticks = itertools.count()
    return SortJob(
        "job-1",
        target,
        cell,
        BOOKS,
        SHELF,
        policy=policy,
        listener=listener,
        clock=lambda: float(next(ticks)),
    )


def transitions(job: SortJob) -> list[tuple[str, str]]:
    return [(e.from_phase, e.to_phase) for e in job.machine.events if e.kind == "transition"]


def assert_valid_history(job: SortJob) -> None:
    events = job.machine.events
    assert [e.seq for e in events] == list(range(len(events)))
    assert events[0].from_phase == "queued"
    for src, dst in transitions(job):
        assert dst in job.machine.transitions[src], f"{src} -> {dst}"
    assert events[-1].to_phase == job.record.state


@pytest.mark.parametrize("layout", [HARD_CASE, ["B", "G", "R", None, None, None], [None, None, None, "R", "G", "B"]])
def test_greedy_fake_planner_reaches_the_target(layout):
    plan = greedy_plan(layout, TARGET)
    shelf = tuple(layout)
    for move in plan.moves:
        shelf = apply_move(shelf, move)
    assert plan.feasible and matches_target(shelf, TARGET)


# normal sort


def test_normal_sort_succeeds_with_one_verification_per_move():
    cell = FakeCell(list(HARD_CASE))
    events = []
    job = make_job(cell, listener=events.append)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert cell.shelf == TARGET
    assert record.initial_shelf == HARD_CASE and record.final_shelf == TARGET
    assert record.moves_done == record.moves_planned == len(record.moves) == 3
    assert record.replans == 0 and record.grasp_retries == 0
    # initial scan: 2 captures; after the places 1 -> 2 and 0 -> 1 their row; after the last (3 -> 0) every
    # row (none while a book in the hand fills the view)
    assert record.scans == 2 + 1 + 1 + 2
    assert [c for c in cell.calls if c.startswith("scan")][2:] == ["scan [0]", "scan [0]", "scan [0]", "scan [1]"]
    # view 1 s x 6, per move pick 3.5 + place 3.5, and each capture's frame period
    assert record.capture_s == pytest.approx(6 * CAPTURE_S)
    assert record.robot_motion_s == pytest.approx(6 * 1.0 + 3 * 7.0 + 6 * CAPTURE_S)
    assert cell.motions() == ["pick 1", "place 2", "pick 0", "place 1", "pick 3", "place 0"]
    assert cell.place_views == [0, 0, 0]  # each place goes on to the view of its row, where the look starts
    per_move = ["moving_to_pick", "grasping", "verifying_grasp", "moving_to_place", "placing", "verifying_place"]
    assert [dst for _, dst in transitions(job)][1:8] == ["planning", *per_move]
    assert_valid_history(job)
    assert events == job.machine.events
    assert [e.move.index for e in events if e.kind == "move"] == [0, 1, 2]
    assert record.started_at is not None and record.finished_at >= record.started_at


def test_a_place_stopped_after_the_release_is_rescanned_and_replanned():
    cell = FakeCell(list(HARD_CASE), stopped_places={0: "after"})
    events = []
    record = make_job(cell, listener=events.append).run()
    assert record.state == "succeeded", record.error
    assert cell.shelf == TARGET and record.replans == 1
    assert any("the place in slot 2 was stopped" in e.reason for e in events)


def test_a_book_put_into_the_destination_during_the_carry_stops_the_place_and_is_placed_around():
    """A person puts R into slot 2 while B is on its way there: the reflex stops the carry, and B (which
    fills the wrist camera's view while held) goes to the free slot the sorter finishes from soonest by
    the last scan; the scan after that place shows what happened and the rest is re-planned."""

    def person(cell: FakeCell, name: str) -> None:
        if name == "place 2" and cell.places == 0:
            cell.shelf[3], cell.shelf[2] = None, cell.shelf[3]  # R from slot 3 to slot 2

    cell = FakeCell(list(HARD_CASE), on_call=person)
    events = []
    record = make_job(cell, listener=events.append).run()
    assert record.state == "succeeded", record.error
    assert cell.shelf == TARGET
    assert cell.motions()[:3] == ["pick 1", "place 2", "place 1"]  # back where it came from
    assert not any(c.startswith("view") for c in cell.calls[cell.calls.index("pick 1") : cell.calls.index("place 1")])
    assert any("the carry to slot 2 was stopped" in e.reason and "placing B in slot 1" in e.reason for e in events)
    assert record.place_retries == 1 and record.replans == 1


def test_stopped_carries_are_bounded():
    cell = FakeCell(list(HARD_CASE), stopped_places={0: "before", 1: "before", 2: "before"})
    record = make_job(cell).run()
    assert record.state == "failed" and "could not place B: stopped at slots 2, " in record.error
    assert record.place_retries == 2 and cell.held == "B"


def test_a_place_the_arm_refuses_before_the_release_fails_the_job():
    record = make_job(FakeCell(list(HARD_CASE), stopped_places={0: "refused"})).run()
    assert record.state == "failed" and "refused the trajectory" in record.error


def test_the_all_rows_policy_looks_at_the_whole_shelf_after_every_move_from_the_row_of_the_place():
    cell = FakeCell(list(HARD_CASE))
    make_job(cell, policy=Policy(post_place_look="all_rows")).run()
    views = [c for c in cell.calls if c.startswith("view")]
    # initial pass; the scan after the first place (in row 0) starts with the row of the place
    assert views[:4] == ["view 0", "view 1", "view 0", "view 1"]
    assert len(views) == 2 + 3 * 2


def test_a_move_between_rows_is_verified_at_the_destination_row_first_then_the_source_row():
    cell = FakeCell([None, "G", None, "R", None, "B"])  # R 3 -> 0, then B 5 -> 2 (the last: every row)
    record = make_job(cell).run()
    assert record.state == "succeeded", record.error
    assert cell.motions() == ["pick 3", "place 0", "pick 5", "place 2"]
    assert cell.place_views == [0, 0]

    def views_after(place: str) -> list[str]:
        return [c for c in cell.calls[cell.calls.index(place) :] if c.startswith("view")]

    assert views_after("place 0")[:2] == ["view 0", "view 1"]  # the arm is at the destination's row
    assert views_after("place 2") == ["view 0", "view 1"]  # after the plan's last move: the whole shelf


def test_already_sorted_shelf_needs_no_motion():
    cell = FakeCell(list(TARGET))
    job = make_job(cell)
    record = job.run()
    assert record.state == "succeeded" and record.moves_done == 0
    assert cell.motions() == []
    assert ("planning", "final_verification") in transitions(job)


# grasp verification and retry


def test_failed_grasp_is_retried_from_a_fresh_look_at_the_slot():
    cell = FakeCell(list(HARD_CASE), failing_grasps={1: 1})
    job = make_job(cell)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert record.grasp_retries == 1 and [m.grasp_attempts for m in record.moves] == [2, 1, 1]
    first = cell.calls.index("pick 1")
    assert cell.calls[first + 1 : first + 4] == ["release", "view 0", "scan [0]"]
    assert ("verifying_grasp", "scanning") in transitions(job)
    assert ("scanning", "moving_to_pick") in transitions(job)


def test_book_slipping_during_the_lift_counts_as_a_failed_grasp():
    cell = FakeCell(list(HARD_CASE), slip_after_lift={3: 1})
    record = make_job(cell).run()
    assert record.state == "succeeded" and record.grasp_retries == 1


def test_grasp_retries_are_bounded():
    cell = FakeCell(list(HARD_CASE), failing_grasps={3: 99})
    record = make_job(cell, policy=Policy(max_grasp_attempts=3)).run()
    assert record.state == "failed"
    assert "could not grasp R in slot 3 in 3 attempts" in record.error
    assert "closed on nothing" in record.error
    assert cell.calls.count("pick 3") == 3


# place verification: drops and disturbances


def test_book_dropped_into_another_slot_is_replanned():
    cell = FakeCell(list(HARD_CASE), drops={0: 4})  # the first book falls into slot 4 on the way
    job = make_job(cell)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert cell.shelf == TARGET and record.replans == 1
    replan = next(e for e in job.machine.events if "re-planning" in e.reason)
    assert "slot 2 shows nothing, expected B; slot 4 shows B, expected empty" in replan.reason
    assert cell.plans[1][0] == ("G", None, None, "R", "B", None)
    # B 1 -> 2 changed row 0 only; B missing there, the job looked at row 1 too before judging
    verification = cell.calls[cell.calls.index("place 2") :]
    assert [c for c in verification if c.startswith("scan")][:2] == ["scan [0]", "scan [1]"]
    assert any("looking at the rest of the shelf" in e.reason for e in job.machine.events)
    # the failed move (B 1->2) is not counted as done: three verified moves after the re-plan
    assert sorted((m.item, m.src, m.dst) for m in record.moves) == [("B", 4, 2), ("G", 0, 1), ("R", 3, 0)]
    assert record.moves_done == record.moves_planned == 3


class Person:
    """Helps a job in needs_help: on that event, `fix` changes the fake shelf, then the job is resumed
    (from the job's own thread, before it starts to wait: the resume must not be lost)."""

    def __init__(self, fix, times: int = 1):
        self.fix, self.times, self.reasons = fix, times, []
        self.job: SortJob | None = None

    def __call__(self, event) -> None:
        if event.to_phase == "needs_help" and event.kind == "transition":
            self.reasons.append(event.reason)
            if len(self.reasons) <= self.times:
                self.fix(self.job.cell)
                self.job.resume()


def helped_job(cell: FakeCell, fix, times: int = 1, target=TARGET, policy: Policy = Policy()) -> tuple[SortJob, Person]:
    person = Person(fix, times)
    person.job = make_job(cell, target=target, policy=policy, listener=person)
    return person.job, person


def put_back(slot: int, cls: str):
    def fix(cell: FakeCell) -> None:
        cell.off_shelf.remove(cls)
        cell.shelf[slot] = cls

    return fix


def test_book_dropped_off_the_shelf_the_rest_is_sorted_and_a_person_is_asked():
    """G falls off the shelf in the second carry: R and B still go to their slots, slot 1 is left empty for G,
    and the job waits for a person; G put back in slot 1 and a resume, the job ends succeeded."""
    cell = FakeCell(list(HARD_CASE), drops={1: None})
    job, person = helped_job(cell, put_back(1, "G"))
    record = job.run()
    assert len(person.reasons) == 1 and "1 G book not on the shelf: put it in slot 1" in person.reasons[0]
    assert record.state == "succeeded", record.error
    assert cell.shelf == TARGET and record.helped == 1 and record.help_needed is None
    phases = [dst for _, dst in transitions(job)]
    assert phases[phases.index("needs_help") + 1] == "scanning"  # a fresh scan after the person's help
    assert_valid_history(job)


def test_a_job_nobody_helps_fails_after_the_help_timeout_with_the_shelf_sorted_as_far_as_it_goes():
    cell = FakeCell(list(HARD_CASE), drops={1: None})
    job, person = helped_job(cell, lambda cell: None, times=0, policy=Policy(help_timeout_s=0.05))
    record = job.run()
    assert record.state == "failed" and "nobody resumed the job within 0.05 s" in record.error
    assert "G book not on the shelf" in record.error
    assert cell.shelf == ["R", None, "B", None, None, None]  # R and B in their target slots, slot 1 open for G


def test_a_book_taken_away_before_the_job_leaves_its_slot_empty_and_asks_for_it():
    cell = FakeCell(["G", None, None, "R", None, None])
    job, person = helped_job(cell, lambda cell: cell.shelf.__setitem__(4, "B"))  # the person puts B anywhere
    record = job.run()
    assert record.state == "succeeded", record.error
    assert "put it in slot 2 (or anywhere on the shelf)" in person.reasons[0]
    assert cell.shelf == TARGET and record.helped == 1


def test_a_lying_book_stops_the_job_before_any_motion_until_a_person_sets_it_upright():
    def set_upright(cell: FakeCell) -> None:
        cell.lying.clear()
        cell.shelf[3] = "R"

    cell = FakeCell(["G", "B", None, None, None, None], lying={3: "R"})
    job, person = helped_job(cell, set_upright)
    calls_before_help = []
    person.fix = lambda c: (calls_before_help.extend(c.motions()), set_upright(c))
    record = job.run()
    assert "a R book lies on its side in slot 3" in person.reasons[0] and "cannot stand it up" in person.reasons[0]
    assert calls_before_help == []  # no motion among a lying book
    assert record.state == "succeeded", record.error and cell.shelf == TARGET


def test_an_unreadable_shelf_is_looked_at_again_then_waits_for_help_and_can_be_cancelled():
    cell = FakeCell(list(HARD_CASE), anomalies=("two_in_slot: slot 2 holds R and G",))

    def cancel_when_waiting(event) -> None:
        if event.to_phase == "needs_help":
            job.cancel("the operator gave up")

    job = make_job(cell, policy=Policy(help_timeout_s=5.0), listener=cancel_when_waiting)
    record = job.run()
    assert record.state == "cancelled" and "the operator gave up" in record.error
    assert cell.calls.count("scan [0]") == 2 and cell.motions() == []  # looked twice, never moved
    assert "cannot be read" in (record.help_needed or "") and "two_in_slot" in record.help_needed


def test_an_extra_book_the_target_has_no_slot_for_is_sorted_around_and_reported():
    cell = FakeCell(["G", "B", None, "R", "R", None])
    job, person = helped_job(cell, lambda cell: cell.shelf.__setitem__(3, None))  # the person takes it away
    record = job.run()
    assert "the target has no place for the R book in slot 3: take it away" in person.reasons[0]
    assert cell.plans[0][1] == ("R", "G", "B", "*", None, None)  # the extra R stays where it stands
    assert record.state == "succeeded", record.error and cell.shelf == TARGET


@pytest.mark.parametrize("look", ["all_rows", "changed_rows"])
def test_a_person_moving_a_book_is_noticed_and_replanned(look):
    """R goes from slot 3 to slot 5 after the first place (1 -> 2, in row 0). Looking at every row sees it
    at once; looking only at the row the move changed sees it when the pick of slot 3 finds nothing."""

    def person(cell: FakeCell, n: int) -> None:
        if n == 0:
            cell.shelf[5], cell.shelf[3] = cell.shelf[3], None

    cell = FakeCell(list(HARD_CASE), on_place=person)
    job = make_job(cell, policy=Policy(post_place_look=look))
    record = job.run()
    assert record.state == "succeeded", record.error
    assert cell.shelf == TARGET and record.replans == 1
    replan = next(e for e in job.machine.events if e.to_phase == "planning" and "re-planning" in e.reason)
    if look == "all_rows":
        assert "slot 3 shows nothing, expected R; slot 5 shows R, expected empty" in replan.reason
        assert cell.plans[1][0] == ("G", None, "B", None, None, "R")
    else:
        assert "slot 3 showed nothing after a failed grasp" in replan.reason
        assert cell.plans[1][0] == (None, "G", "B", None, None, "R") and record.grasp_retries == 1
    assert record.moves_planned == record.moves_done


def test_replans_are_bounded():
    def restless_person(cell: FakeCell, n: int) -> None:
        occupied = [k for k, s in enumerate(cell.shelf) if s is not None]
        empty = [k for k, s in enumerate(cell.shelf) if s is None]
        cell.shelf[empty[-1]], cell.shelf[occupied[0]] = cell.shelf[occupied[0]], None

    cell = FakeCell(list(HARD_CASE), on_place=restless_person)
    record = make_job(cell, policy=Policy(max_replans=2)).run()
    assert record.state == "failed" and record.replans == 2
    assert "gave up after 2 re-plans" in record.error


def test_infeasible_plan_fails_with_the_sorters_reason():
    cell = FakeCell(list(HARD_CASE), plan_reply=Plan(False, (), "target needs two R, the shelf has one"))
    record = make_job(cell).run()
    assert record.state == "failed" and "target needs two R" in record.error


def test_a_failing_primitive_fails_the_job_with_the_phase():
    def unreachable(cell: FakeCell, name: str) -> None:
        if name == "place 2":
            raise StepFailed("unreachable: no IK solution for slot 2")

    record = make_job(FakeCell(list(HARD_CASE), on_call=unreachable)).run()
    assert record.state == "failed"
    assert record.error.startswith("moving_to_place: unreachable") and "still holds a book" in record.error


# cancellation


def test_cancel_between_steps_stops_before_the_next_motion():
    cell = FakeCell(list(HARD_CASE))
    jobs = []
    job = make_job(cell, listener=lambda e: jobs[0].cancel() if e.to_phase == "planning" else None)
    jobs.append(job)
    record = job.run()
    assert record.state == "cancelled" and "during planning" in record.error
    assert cell.motions() == [] and cell.stops >= 1
    assert_valid_history(job)


def test_cancel_during_a_motion_ends_after_it_without_placing():
    cell = FakeCell(list(HARD_CASE))
    job = make_job(cell)
    cell.on_call = lambda c, name: job.cancel() if name == "pick 1" else None
    record = job.run()
    assert record.state == "cancelled" and "during grasping" in record.error
    assert cell.motions() == ["pick 1"] and cell.stops == 1
    assert "still holds a book" in record.error


# lost dependencies


def test_lost_dependency_pauses_and_resumes():
    def motion_dies_once(cell: FakeCell, name: str) -> None:
        if name == "pick 1" and "wait ['motion']" not in cell.calls:
            cell.lose("motion")

    cell = FakeCell(list(HARD_CASE), on_call=motion_dies_once)
    job = make_job(cell)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert ("moving_to_pick", "paused") in transitions(job) and ("paused", "moving_to_pick") in transitions(job)
    paused = next(e for e in job.machine.events if e.to_phase == "paused")
    assert "motion lost" in paused.reason
    assert cell.stops >= 1


def test_lost_during_a_pick_with_the_book_in_hand_resumes_without_picking_again():
    cell = FakeCell(list(HARD_CASE), lose_after_grasp="motion")
    job = make_job(cell)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert cell.motions()[:2] == ["pick 1", "place 2"]
    resumed = transitions(job).index(("paused", "moving_to_pick"))
    assert transitions(job)[resumed + 1 : resumed + 3] == [
        ("moving_to_pick", "grasping"),
        ("grasping", "verifying_grasp"),
    ]


def test_dependency_that_stays_away_fails_the_job_with_a_clear_reason():
    cell = FakeCell(list(HARD_CASE), comes_back=False)
    cell.on_call = lambda c, name: c.lose("perception") if name.startswith("scan") and c.places == 1 else None
    record = make_job(cell, policy=Policy(dependency_timeout_s=5)).run()
    assert record.state == "failed"
    assert record.error == "perception did not come back within 5 s (lost during verifying_place)"


def test_missing_dependency_before_a_step_pauses_without_calling_it():
    cell = FakeCell(list(HARD_CASE), missing={"sorter"})
    job = make_job(cell)
    record = job.run()
    assert record.state == "succeeded"
    assert "wait ['sorter']" in cell.calls
    assert transitions(job)[0] == ("queued", "scanning") and ("scanning", "paused") in transitions(job)


def test_every_motion_is_told_of_the_books_the_job_believes_stand_on_the_shelf():
    """The job keeps the books' positions (motion's obstacles): what the scans saw, less the book in the
    hand, plus the one set down until a scan shows it."""
    cell = FakeCell(list(HARD_CASE))  # G, B, _, R: first move B 1 -> 2
    job = make_job(cell)
    assert job.run().state == "succeeded"
    told = dict(
        cell.obstacles_seen[: next(i for i, (m, _) in enumerate(cell.obstacles_seen) if m.startswith("place")) + 1]
    )
    first_view = cell.obstacles_seen[0]
    assert first_view == ("view 0", [])  # nothing seen yet
    assert told["pick 1"] == [slot_center(0), slot_center(3)]  # not the book it picks
    assert told["place 2"] == [slot_center(0), slot_center(3)]  # nor the one in the hand
    after_place = cell.obstacles_seen[cell.obstacles_seen.index(("place 2", told["place 2"])) + 1]
    placed_center = SHELF.book_center(2, BOOK_SIZE[2])
    assert after_place[0].startswith("view") and placed_center in after_place[1]  # set down: in the way until a scan


def test_each_pick_tells_motion_the_place_that_follows_it():
    """Motion plans the place while the pick runs, and uses that plan only if the place asked for is the
    same: the job must name, before the pick, the very place it asks for after it."""
    cell = FakeCell(list(HARD_CASE))
    assert make_job(cell).run().state == "succeeded"
    assert len(cell.places_asked) == 3 and cell.places_ahead == cell.places_asked
    off = FakeCell(list(HARD_CASE))
    assert make_job(off, policy=Policy(plan_ahead=False)).run().state == "succeeded"
    assert off.places_ahead == [None] * 3 and off.places_asked == cell.places_asked


def test_an_object_of_no_known_color_is_sorted_around_and_reported():
    cell = FakeCell(["G", "B", None, "R", "?", None])  # "?": perception's occupied-but-no-color slot
    job, person = helped_job(cell, lambda cell: cell.shelf.__setitem__(4, None))
    record = job.run()
    assert "slot 4 holds an object of no known color (left in place): take it away" in person.reasons[0]
    assert cell.plans[0] == (("G", "B", None, "R", "?", None), ("R", "G", "B", None, "?", None))
    assert record.state == "succeeded", record.error and cell.shelf == TARGET


def test_an_object_of_no_known_color_where_the_target_wants_a_book_stops_the_job_before_any_motion():
    cell = FakeCell(["?", "G", "B", "R", None, None])
    moved_before_help = []
    job, person = helped_job(
        cell, lambda cell: (moved_before_help.extend(cell.motions()), cell.shelf.__setitem__(0, None))
    )
    record = job.run()
    assert "slot 0 holds an object of no known color where the target wants R" in person.reasons[0]
    assert moved_before_help == [] and record.state == "succeeded", record.error


def test_an_object_of_no_known_color_in_a_dont_care_slot_is_left_there_and_the_job_succeeds():
    cell = FakeCell(["G", "B", None, "R", "?", None])
    record = make_job(cell, target=["R", "G", "B", None, "*", None]).run()
    assert record.state == "succeeded", record.error and cell.shelf == ["R", "G", "B", None, "?", None]


def test_an_extra_book_standing_where_the_target_wants_another_is_moved_to_a_free_slot_and_reported():
    """A person put a second R into slot 2, which the target wants B in: the R goes where the target wants
    nothing, B into slot 2, and the person is told where the extra R stands."""
    cell = FakeCell([None, None, "R", "R", "B", "G"])
    fixes = []

    def take_the_extra(cell: FakeCell) -> None:
        slot = next(k for k in (3, 4, 5) if cell.shelf[k] == "R")
        fixes.append(slot)
        cell.shelf[slot] = None

    job, person = helped_job(cell, take_the_extra)
    record = job.run()
    assert record.state == "succeeded", record.error
    assert f"the target has no place for the R book in slot {fixes[0]}: take it away" in person.reasons[0]
    assert cell.shelf == TARGET
