"""Perception on real renders of the simulated cell: the arm moves to the configured view poses,
the wrist camera captures, and the scan is compared with the simulator's truth."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from lab.scanning import localization_errors, scan_shelf
from schemas.config import BookClassConfig, BookConfig, CellConfig
from schemas.settings import SimSettings
from schemas.sim import SimFault
from services.perception.pipeline import Perception
from services.sim_arm.simulator import Simulator
from sonrt.camera import CameraPose, mount_transform
from sonrt.config import load_cell_config

LAYOUTS = 120  # seeded random layouts per condition (bench/perception.py --layouts N scans any number)


@pytest.fixture(scope="module")
def perception(cell, colors):
    return Perception(cell, colors)


def scan_layouts(cell, perception, settings: SimSettings, count: int):
    """Scan `count` seeded random layouts: (mismatches, localization errors (N, 3))."""
    sim = Simulator(cell, settings)
    mismatches, errors = [], []
    try:
        for seed in range(count):
            layout = sim.reset(seed=seed)
            state, views = scan_shelf(sim, perception)
            if state.slots != layout or not state.ok:
                mismatches.append((seed, layout, state.slots, [a.detail for a in state.anomalies]))
            errors.extend(e for _, _, e in localization_errors(perception, views, sim.truth()))
    finally:
        sim.close()
    return mismatches, np.array(errors)


@pytest.fixture(scope="module")
def nominal_run(cell, perception):
    return scan_layouts(cell, perception, SimSettings.ideal(), LAYOUTS)


def test_the_scanned_shelf_equals_the_layout_in_every_case(nominal_run):
    mismatches, _ = nominal_run
    assert mismatches == []


def test_book_centers_are_localized_within_millimeters(nominal_run):
    _, errors = nominal_run
    norms = np.linalg.norm(errors, axis=1)
    assert len(norms) == LAYOUTS * 3  # three books per layout, each seen in its row's view
    assert np.median(norms) < 0.005
    assert np.percentile(norms, 95) < 0.010


def test_the_scan_holds_with_depth_noise_holes_and_lighting_varied(cell, perception):
    settings = SimSettings.ideal(depth_noise=0.002, depth_hole_fraction=0.05, lighting_variation=0.2, noise_seed=11)
    mismatches, errors = scan_layouts(cell, perception, settings, LAYOUTS)
    assert mismatches == []
    norms = np.linalg.norm(errors, axis=1)
    assert np.median(norms) < 0.005 and np.percentile(norms, 95) < 0.010


def predicted_shift(camera_pose: CameraPose, cell: CellConfig, q, fault: SimFault, point: np.ndarray) -> np.ndarray:
    """How far perception, trusting the nominal mount, moves a point the real (offset) camera sees."""
    base_from_nominal = camera_pose.base_from_camera(q)
    nominal = mount_transform(cell.camera)
    real = pin.SE3(  # as the simulator applies the fault: offset rotation first, in the mount frame
        pin.rpy.rpyToMatrix(*fault.camera_mount_offset_rpy) @ nominal.rotation,
        nominal.translation + np.array(fault.camera_mount_offset_xyz),
    )
    base_from_real = base_from_nominal * nominal.inverse() * real
    return base_from_nominal.act(base_from_real.actInv(point)) - point


@pytest.mark.parametrize(
    "offset_xyz, offset_rpy",
    [((0.01, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.0, -0.008, 0.004), (0.0, 0.0, 0.0)), ((0.0, 0.0, 0.0), (0.02, 0.0, 0.0))],
)
def test_a_camera_mount_offset_moves_the_estimates_as_the_geometry_predicts(cell, perception, offset_xyz, offset_rpy):
    """The paper's failure: a miscalibrated hand-eye transform. One view cannot reveal it: the estimates
    move by what the wrong extrinsic predicts, well past the nominal error."""
    fault = SimFault(camera_mount_offset_xyz=offset_xyz, camera_mount_offset_rpy=offset_rpy)
    sim = Simulator(cell, SimSettings.ideal())
    measured, predicted = [], []
    try:
        sim.inject_fault(fault)
        for seed in range(5):
            sim.reset(seed=seed)
            _, views = scan_shelf(sim, perception)
            for book, view, error in localization_errors(perception, views, sim.truth()):
                measured.append(error)
                predicted.append(predicted_shift(perception.camera_pose, cell, view.q, fault, np.array(book.position)))
    finally:
        sim.close()
    measured, predicted = np.array(measured), np.array(predicted)
    assert np.median(np.linalg.norm(predicted, axis=1)) > 0.008  # the fault is big enough to matter
    assert np.median(np.linalg.norm(measured, axis=1)) > 0.007, "the offset should push the error past the nominal"
    # each book's error is the predicted shift, up to the nominal error and the book-shape model
    assert np.max(np.linalg.norm(measured - predicted, axis=1)) < 0.004


def test_a_book_of_no_known_color_is_seen_in_depth_and_reported(cell, perception):
    """A yellow book the simulator renders but the color dictionary does not know."""
    yellow = cell.model_copy(
        update={
            "classes": {**cell.classes, "Y": BookClassConfig(rgba=(0.9, 0.85, 0.1, 1.0))},
            "books": [*cell.books, BookConfig(id="book_y", cls="Y", size=cell.books[0].size)],
        }
    )
    sim = Simulator(yellow, SimSettings.ideal())
    try:
        layout = ["Y", "R", None, None, "G", "B"]
        sim.reset(layout=layout)
        state, _ = scan_shelf(sim, Perception(yellow, perception.colors, perception.camera_pose.arm))
    finally:
        sim.close()
    assert state.slots == [None, "R", None, None, "G", "B"]
    assert [(a.kind, a.slot) for a in state.anomalies] == [("unknown_occupied", 0)]
    assert not state.ok


def test_a_three_row_shelf_is_read_row_by_row(colors):
    """Rows are real: the sim builds a third row, motion's derived view poses look at each, perception reads them."""
    three = load_cell_config("tests/data/three_rows.yaml")
    sim = Simulator(three, SimSettings(noise_seed=4))
    try:
        for seed in (1, 5, 8):
            layout = sim.reset(seed=seed)
            state, _ = scan_shelf(sim, Perception(three, colors))
            assert state.rows_scanned == [0, 1, 2] and state.ok, state.anomalies
            assert state.slots == layout and len(state.books) == 3
    finally:
        sim.close()


@pytest.mark.parametrize("settings", [SimSettings.ideal(), SimSettings()], ids=["ideal", "realistic"])
def test_a_knocked_over_book_is_reported_lying_in_its_slot_in_every_slot(cell, perception, settings):
    """A book on its side is one lying book in its slot, not six phantoms (or nothing: those nearest the
    row below would be dropped), and the slot does not read as empty-and-fine."""
    sim = Simulator(cell, settings)
    try:
        for slot in range(cell.shelf.num_slots):
            layout = [None] * cell.shelf.num_slots
            layout[slot], layout[(slot + 1) % 6], layout[(slot + 3) % 6] = "B", "R", "G"
            sim.reset(layout=layout)
            sim.disturb(slot, None, "knock")
            state, _ = scan_shelf(sim, perception)
            assert [(a.kind, a.slot, a.classes) for a in state.anomalies] == [("lying", slot, ["B"])], slot
            assert state.slots == [token if k != slot else None for k, token in enumerate(layout)]
    finally:
        sim.close()
