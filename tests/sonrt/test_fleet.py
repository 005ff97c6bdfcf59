"""The fleet file and each pool member's share of it."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from schemas.fleet import FleetConfig
from sonrt.fleet import load_fleet, numbered_fleet, write_fleet
from sonrt.shared import share


def test_each_cell_has_exactly_one_server_in_a_pool():
    cells = [f"c{k}" for k in range(7)]
    shares = [share(cells, index, 3) for index in range(3)]
    assert shares == [["c0", "c3", "c6"], ["c1", "c4"], ["c2", "c5"]]
    assert sorted(c for s in shares for c in s) == sorted(cells)
    assert share(cells, 0, 1) == cells


def test_a_fleet_file_round_trips_and_its_relative_cell_configs_are_next_to_it(tmp_path):
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "fleet.yaml"
    path.write_text("cells:\n  - id: left\n    cell_config: shelves/left.yaml\n    api_port: 8101\n  - id: right\n")
    fleet = load_fleet(path)
    assert fleet.ids == ["left", "right"]
    assert (
        fleet.cell("left").cell_config == tmp_path / "sub" / "shelves" / "left.yaml"
        and fleet.cell("right").cell_config is None
    )
    assert load_fleet(write_fleet(fleet, tmp_path / "again.yaml")) == fleet


@pytest.mark.parametrize(
    "text, words",
    [
        ("cells:\n  - id: a\n  - id: a\n", "unique"),
        ("cells: []\n", "at least 1"),
        ("cells:\n  - id: 'a/b'\n", "pattern"),
        ("cells:\n  - id: '*'\n", "pattern"),
        ("cells:\n  - id: a\n    shelf: 3\n", "Extra inputs"),
    ],
)
def test_a_bad_fleet_file_is_refused_with_its_reason(tmp_path, text, words):
    path = tmp_path / "fleet.yaml"
    path.write_text(text)
    with pytest.raises(ValidationError, match=words):
        load_fleet(path)


def test_an_unreadable_fleet_file_says_which(tmp_path):
    with pytest.raises(ValueError, match="cannot read the fleet file"):
        load_fleet(tmp_path / "missing.yaml")


def test_without_a_fleet_file_the_fleet_is_this_processs_cell(monkeypatch):
    monkeypatch.setenv("SONRT_CELL", "solo")
    monkeypatch.delenv("SONRT_FLEET_CONFIG", raising=False)
    assert load_fleet().ids == ["solo"]
    assert numbered_fleet(3).ids == ["cell1", "cell2", "cell3"]
    assert isinstance(numbered_fleet(1), FleetConfig)
