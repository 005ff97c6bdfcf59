"""The job's pure judgements: the gripper's width after a grasp, and books by class."""

from schemas.config import BookConfig
from services.executive.cell import GraspResult
from services.executive.checks import book_thicknesses, grasp_problem, width_problem
from tests.services.executive.fake_cell import OPEN_WIDTH, THICKNESS
from tests.services.executive.test_sort_job import BOOKS


def test_width_problem_tells_closed_open_and_wrong_widths_apart():
    assert width_problem(0.034, [0.035], 0.006) is None
    assert "no book between them" in width_problem(0.001, [0.035], 0.006)
    assert "stayed open" in width_problem(0.08, [0.035], 0.006)
    assert "matches no book" in width_problem(0.040, [0.03, 0.05], 0.006)


def test_grasp_problem_needs_the_book_still_held_after_the_lift():
    assert grasp_problem(GraspResult(THICKNESS, True, 1.0), [THICKNESS], 0.006) is None
    assert "closed on nothing" in grasp_problem(GraspResult(THICKNESS, False, 1.0), [THICKNESS], 0.006)
    assert "after the lift the fingers closed" in grasp_problem(GraspResult(0.0, True, 1.0), [THICKNESS], 0.006)


def test_a_pick_stopped_part_way_is_judged_by_the_width_alone():
    stopped = "stopped by the collision reflex at t=1.20s"
    assert grasp_problem(GraspResult(THICKNESS, False, 1.0, stopped=stopped), [THICKNESS], 0.006) is None
    problem = grasp_problem(GraspResult(OPEN_WIDTH, False, 1.0, stopped=stopped), [THICKNESS], 0.006)
    assert problem.startswith(f"the pick was stopped ({stopped}) and the gripper stayed open")


def test_book_thicknesses_per_class():
    books = BOOKS + [BookConfig(id="thick_r", cls="R", size=(0.05, 0.13, 0.2))]
    assert book_thicknesses(books) == {"R": (THICKNESS, 0.05), "G": (THICKNESS,), "B": (THICKNESS,)}
