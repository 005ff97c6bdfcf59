"""The mount check: books shifted alike raise the alarm, one book off centre does not; on real renders
of the cell, with and without a camera mount error."""

from __future__ import annotations

import numpy as np
import pytest

from lab.scanning import scan_shelf
from schemas.perception import Anomaly, BookOffset
from schemas.settings import SimSettings
from schemas.sim import SimFault
from services.perception.drift import SHIFT_THRESHOLD_M, mount_check, unreadable
from services.perception.pipeline import Perception
from services.sim_arm.simulator import Simulator


def offsets(*vectors_mm) -> list[BookOffset]:
    return [
        BookOffset(slot=k, cls="RGB"[k % 3], offset=tuple(v / 1e3 for v in vector))
        for k, vector in enumerate(vectors_mm)
    ]


def test_books_shifted_alike_beyond_the_threshold_are_a_drift():
    check = mount_check(offsets((2, 19, -5), (1, 21, -6), (3, 18, -4)), [], rows=2)
    assert check.shifted and check.drift and not check.unreadable
    assert check.agreeing == 3 and check.books == 3
    assert check.shift_norm_mm == pytest.approx(np.linalg.norm([2, 19, -5]), abs=0.5)


def test_one_book_set_down_off_centre_is_not_a_drift():
    check = mount_check(offsets((1, 1, 0), (0, 25, 0), (-1, 0, 1)), [], rows=2)
    assert not check.shifted and not check.drift
    assert check.shift_norm_mm < SHIFT_THRESHOLD_M * 1e3


def test_a_single_book_cannot_tell_a_moved_camera_from_a_moved_book():
    assert not mount_check(offsets((0, 30, 0)), [], rows=2).shifted


def test_no_readable_row_is_a_drift_of_its_own():
    check = mount_check(offsets((0, 50, 0)), [0, 1], rows=2)
    assert check.unreadable and check.drift and not check.shifted
    assert not mount_check(offsets((0, 50, 0)), [0], rows=2).drift  # one row still reads


def test_what_makes_a_row_unreadable():
    between = Anomaly(kind="between_slots", slot=1, detail="")
    outside = Anomaly(kind="outside_shelf", slot=1, detail="")
    assert unreadable([between]) and not unreadable([outside]) and not unreadable([])


@pytest.fixture(scope="module")
def sim():
    settings = SimSettings(noise_seed=3)  # the realistic camera: noise, holes, varying light
    sim = Simulator(settings=settings)
    yield sim
    sim.close()


@pytest.mark.parametrize(
    "xyz, rpy, drift",
    [
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False),
        ((0.02, 0.0, 0.0), (0.0, 0.0, 0.0), True),  # the 2 cm along x
        ((0.0, 0.0, 0.01), (0.0, 0.035, 0.0), True),  # 1 cm up with 2 degrees of pitch
    ],
)
def test_real_scans_raise_the_alarm_with_a_moved_mount_and_not_without(sim, cell, colors, xyz, rpy, drift):
    sim.inject_fault(SimFault(camera_mount_offset_xyz=xyz, camera_mount_offset_rpy=rpy))
    try:
        for seed in (2, 9):
            sim.reset(seed=seed)
            state, _ = scan_shelf(sim, Perception(cell, colors))
            assert state.mount_check.drift is drift, (seed, state.mount_check)
    finally:
        sim.inject_fault(SimFault(camera_mount_offset_xyz=(0, 0, 0), camera_mount_offset_rpy=(0, 0, 0)))
