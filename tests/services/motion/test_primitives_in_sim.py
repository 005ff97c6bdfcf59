"""Pick and place in the real simulator (MuJoCo contact physics), for every ordered pair of slots."""

import contextlib

import numpy as np
import pytest

from schemas.arm import GripperMove
from schemas.sim import SimFault
from services.motion.executor import ExecutionError, execute_plan, plan_reply
from services.motion.grasps import BookBox, slot_center
from services.motion.primitives import Planner
from services.sim_arm.simulator import Simulator
from sonrt.config import load_cell_config

CELL = load_cell_config()
SLOTS = range(CELL.shelf.num_slots)
PAIRS = [(a, b) for a in SLOTS for b in SLOTS if a != b]


@pytest.fixture(scope="module")
def sim():
    simulator = Simulator(CELL)
    yield simulator
    simulator.close()


@pytest.fixture(scope="module")
def planner():
    return Planner(CELL)


def scene_for(source: int, target: int):
    """The moved book (class R) in `source`, the two others in the first slots that are neither end."""
    book = BookBox.of(CELL.books[0])
    layout = [None] * CELL.shelf.num_slots
    layout[source] = CELL.books[0].cls
    neighbours = [s for s in SLOTS if s not in (source, target)][: len(CELL.books) - 1]
    others = {}
    for slot, other in zip(neighbours, CELL.books[1:]):
        layout[slot] = other.cls
        # Obstacles where a perfect perception would see them: the config's standing pose of each slot.
        others[other.id] = (slot_center(CELL.shelf, slot, BookBox.of(other)), BookBox.of(other))
    return book, layout, others


@pytest.mark.parametrize("source,target", PAIRS)
def test_pick_and_place_moves_the_book_upright_without_arm_contact(sim, planner, source, target):
    book, layout, others = scene_for(source, target)
    for strategy in ("direct", "via_home"):
        sim.reset(layout=layout)
        pick = planner.pick(
            np.array(sim.arm_state().q), slot_center(CELL.shelf, source, book), book, others, strategy=strategy
        )
        picked = execute_plan(sim, plan_reply("pick", pick))
        # as the executive places: on to the view of the destination's row
        row = target // CELL.shelf.slots_per_row
        place = planner.place(np.array(sim.arm_state().q), target, book, others, strategy=strategy, then_view=row)
        placed = execute_plan(sim, plan_reply("place", place))

        assert picked.contacts == [] and placed.contacts == [], strategy
        assert sim.truth().arm_contacts == [], strategy
        truth = sim.truth()
        moved = next(b for b in truth.books if b.id == CELL.books[0].id)
        assert moved.slot == target and moved.upright, (strategy, moved)
        assert truth.layout[source] is None
        expected = list(layout)
        expected[source], expected[target] = None, layout[source]
        assert truth.layout == expected, strategy


# Grasps a few mm off centre (as perception may give) that used to end with the slipped book thrown over.
SLIPS_THAT_TOPPLED = [(3, (-3.0, 1.8, -2.7)), (5, (-2.4, 4.0, 0.5))]


@pytest.mark.parametrize("slot,offset_mm", SLIPS_THAT_TOPPLED)
def test_a_lift_slip_off_centre_leaves_the_book_standing_in_its_slot(sim, planner, slot, offset_mm):
    """An incomplete grasp: the book slides out of the pads as it is lifted and must stay upright in its
    slot, with the fingers closed on nothing, so that a second grasp can take it."""
    layout = ["R", "G", None, None, None, None]
    layout[slot] = "B"
    sim.reset(layout=layout)
    sim.inject_fault(SimFault(slip_next_grasp=True, slip_when="lift"))
    book = BookBox.of(CELL.books[0])
    others = {c: (slot_center(CELL.shelf, s, book), book) for s, c in enumerate(layout) if c not in (None, "B")}
    centroid = slot_center(CELL.shelf, slot, book) + np.array(offset_mm) * 1e-3
    pick = planner.pick(np.array(sim.arm_state().q), centroid, book, others)
    # the reflex may stop the retreat once the book is loose: where the book stands is what counts
    with contextlib.suppress(ExecutionError):
        execute_plan(sim, plan_reply("pick", pick))
    sim.gripper_move(GripperMove(width=0.08))
    sim.idle(1.0)
    truth = sim.truth()
    slipped = next(b for b in truth.books if b.id == "book_b")
    assert slipped.slot == slot and slipped.upright, slipped
    assert truth.layout == layout
