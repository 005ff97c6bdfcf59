"""The sorter's wire messages: the issue's contract, and what a malformed request is told."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from schemas.sorter import MAX_SLOTS, Move, PlanReply, PlanRequest, apply_move, matches_target


def test_the_issue_request_and_reply_parse():
    req = PlanRequest.model_validate_json(
        '{"current": ["G","B",null,"R",null,null], "target": ["R","G","B",null,null,null],'
        ' "strategy": "optimal", "slot_positions": null}'
    )
    assert req.current == ["G", "B", None, "R", None, None] and req.strategy == "optimal"
    minimal = PlanRequest.model_validate_json('{"current": ["G", null], "target": [null, "G"]}')
    assert minimal.strategy == "optimal" and minimal.slot_positions is None
    reply = PlanReply.model_validate_json(
        '{"feasible": true, "moves": [{"item": "B", "src": 1, "dst": 2}, {"item": "G", "src": 0, "dst": 1},'
        ' {"item": "R", "src": 3, "dst": 0}], "num_moves": 3, "lower_bound": 3, "travel_m": 0.45,'
        ' "strategy": "optimal", "reason": null}'
    )
    assert reply.moves[0] == Move(item="B", src=1, dst=2)
    assert set(json.loads(reply.model_dump_json())) == {
        "feasible",
        "moves",
        "num_moves",
        "lower_bound",
        "travel_m",
        "strategy",
        "reason",
    }


@pytest.mark.parametrize(
    "payload, words",
    [
        ({"current": ["R", None], "target": ["R"]}, "current has 2 slots, target 1"),
        ({"current": [], "target": []}, "at least 1"),
        ({"current": ["*", None], "target": ["R", None]}, 'current[0]: "*" (don\'t care) is allowed in target only'),
        ({"current": ["R", ""], "target": ["R", None]}, "current[1]: '' is not an item class"),
        ({"current": ["R", None], "target": ["_", None]}, "target[0]: '_' is not an item class"),
        ({"current": ["R B", None], "target": ["R", None]}, "comma or white space"),
        ({"current": ["R", None], "target": ["R", "a,b"]}, "comma or white space"),
        ({"current": ["R" * 65], "target": [None]}, "longer than 64"),
        ({"current": [5], "target": [None]}, "string"),
        ({"current": ["R"], "target": ["R"], "strategy": "fastest"}, "strategy"),
        ({"current": ["R"], "target": ["R"], "slot_positions": [[0, 0, 0], [1, 0, 0]]}, "2 points for 1 slots"),
        ({"current": ["R"], "target": ["R"], "slot_positions": [[0, 0]]}, "slot_positions"),
        ({"current": ["R"], "target": ["R"], "slot_positions": [[0, float("nan"), 0]]}, "finite number"),
        ({"current": ["R"], "target": ["R"], "speed": 1}, "Extra inputs are not permitted"),
        ({"current": ["R"] * (MAX_SLOTS + 1), "target": ["R"] * (MAX_SLOTS + 1)}, f"at most {MAX_SLOTS}"),
    ],
)
def test_malformed_requests_say_what_is_wrong(payload, words):
    with pytest.raises(ValidationError) as info:
        PlanRequest.model_validate(payload)
    assert words in str(info.value)


def test_reply_checks_its_own_count():
    with pytest.raises(ValidationError, match="num_moves 2 but 1 moves"):
        PlanReply(
            feasible=True,
            moves=[Move(item="R", src=0, dst=1)],
            num_moves=2,
            lower_bound=1,
            travel_m=0.1,
            strategy="optimal",
        )
    with pytest.raises(ValidationError):
        Move(item="R", src=-1, dst=0)


def test_matches_target_treats_star_as_dont_care():
    assert matches_target(["R", "G", None], ["R", "*", None])
    assert not matches_target(["R", "G", "B"], ["R", "*", None])
    assert not matches_target(["R", "G"], ["R", "G", None])


def test_apply_move_empties_the_source_and_fills_the_destination():
    assert apply_move(["G", None, "B"], Move(item="G", src=0, dst=1)) == (None, "G", "B")
