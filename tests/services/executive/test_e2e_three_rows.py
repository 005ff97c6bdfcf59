"""Rows are real: the whole cell (`sonrt up`) on a three-row shelf (tests/data/three_rows.yaml, no view
poses listed) sorts seeded layouts through the REST API, and the final shelf agrees with truth."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.cell import Cell, cell_over_rest

pytestmark = pytest.mark.e2e

CELL = "e2ethree"
CONFIG = Path(__file__).resolve().parents[2] / "data" / "three_rows.yaml"
TARGET = ["R", "G", "B", None, None, None, None, None, None]


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    env = {"SONRT_CELL_CONFIG": str(CONFIG), "SONRT_RECORDINGS_DIR": str(tmp_path_factory.mktemp("recordings"))}
    with cell_over_rest(tmp_path_factory, CELL, [], 20, make=lambda api, node, _e, _env: Cell(api, node), env=env) as c:
        yield c


@pytest.mark.parametrize(
    "layout", [[None, None, None, None, "B", None, "G", None, "R"], ["B", None, None, None, None, "R", None, "G", None]]
)
def test_a_three_row_shelf_sorts(cell, layout):
    assert cell.reset(layout=layout) == layout
    job = cell.sort(target=TARGET)
    assert job.state == "succeeded", job.error
    assert job.initial_shelf == layout and job.final_shelf == TARGET and job.scans >= 3
    assert cell.truth() == TARGET
