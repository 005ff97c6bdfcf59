"""The text form of a shelf, shared by the CLI commands, the executive and the evaluation."""

import pytest

from schemas.common import parse_shelf, shelf_text


def test_parse_shelf():
    assert parse_shelf("G,B,_,R,_,_") == ["G", "B", None, "R", None, None]
    assert parse_shelf(" R , * ,_") == ["R", "*", None]
    with pytest.raises(ValueError, match="empty slot token"):
        parse_shelf("G,,B")


def test_shelf_text_round_trips_and_marks_an_unknown_shelf():
    assert shelf_text(parse_shelf("G,*,_")) == "G,*,_"
    assert shelf_text(None) == "?"
