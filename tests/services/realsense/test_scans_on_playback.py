"""Perception on frames that went through librealsense: the scan views of 50 seeded layouts, rendered by
the simulator, pushed through a software_device into librealsense's recorder, played back and converted by
the driver's code, read as on the simulator's own frames (lab/realsense_scans.py; bench/realsense.py
prints the figures)."""

from __future__ import annotations

import numpy as np
import pytest

from lab.realsense_scans import compare, played_back, record_scans

LAYOUTS = 50
SAME_WITHIN_M = 0.001  # a book's position on the two paths (the z16 depth is whole millimetres)


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    path = tmp_path_factory.mktemp("scans") / "scans.db3"
    views = record_scans(path, LAYOUTS)
    return views, compare(played_back(path, views), views)


def test_every_view_of_every_layout_is_played_back(comparison):
    views, compared = comparison
    assert len(compared) == len(views) == LAYOUTS * 2  # two rows, one view each
    assert sorted({v.seed for v in compared}) == list(range(LAYOUTS))


def test_the_played_back_frames_read_the_same_slots(comparison):
    _, compared = comparison
    assert [(v.seed, v.row) for v in compared if not v.same_tokens] == []


def test_the_played_back_frames_localise_each_book_within_a_millimetre_of_the_simulators_own(comparison):
    _, compared = comparison
    offsets = np.array([o for v in compared for o in v.offsets])
    assert len(offsets) >= LAYOUTS * 3  # every book seen in at least one view of its layout
    assert np.max(offsets) < SAME_WITHIN_M, [
        (v.seed, v.row, v.offsets) for v in compared if max(v.offsets) >= SAME_WITHIN_M
    ]
    played = np.array([e for v in compared for e in v.errors_played])
    assert len(played) == LAYOUTS * 3 and np.all(np.isfinite(played))  # each book in its own row's view
