"""services.motion.ahead: a place planned during the pick is used only for that place, from where it starts."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from schemas.motion import BookObstacle, MotionPlanReply, MotionRequest
from services.motion.ahead import START_TOLERANCE_RAD, PlannedAhead, usable

PLACE = MotionRequest(primitive="place", slot=4, row=1, obstacles=[BookObstacle(centroid=(0.6, 0.1, 0.5))])
PLAN = MotionPlanReply(primitive="place", steps=[], duration_s=1.0, checks=[])
START = np.linspace(-0.5, 0.5, 7)


def test_the_same_place_with_the_arm_where_the_pick_ended_takes_the_plan():
    ahead = PlannedAhead(PLACE, START, PLAN)
    assert usable(ahead, PLACE.model_copy(deep=True), START + 0.9 * START_TOLERANCE_RAD)[0] is PLAN


def test_anything_else_is_planned_anew():
    ahead = PlannedAhead(PLACE, START, PLAN)
    moved = START.copy()
    moved[3] += 1.1 * START_TOLERANCE_RAD  # the arm was pushed, or did not settle there
    assert usable(ahead, PLACE, moved) == (None, "the arm stands 2.2 mrad from where the pick's plan ended")
    assert usable(ahead, PLACE.model_copy(update={"slot": 5}), START)[0] is None
    assert usable(ahead, PLACE.model_copy(update={"obstacles": []}), START)[0] is None  # the belief changed
    assert usable(ahead, PLACE.model_copy(update={"row": 0}), START)[0] is None
    assert usable(ahead, PLACE.model_copy(update={"q_start": START.tolist()}), START)[0] is None
    assert usable(PlannedAhead(PLACE, START, None), PLACE, START)[0] is None  # planning it failed


def test_only_a_pick_plans_a_place_ahead():
    pick = {"primitive": "pick", "centroid": (0.6, 0.0, 0.5)}
    place = PLACE.model_dump()
    MotionRequest.model_validate({**pick, "then": place})
    for wrong in (
        {"primitive": "view", "row": 0, "then": place},
        {**pick, "then": {"primitive": "view", "row": 0}},
        {**pick, "then": {**place, "q_start": [0.0] * 7}},
        {**pick, "then": {**pick, "then": place}},
    ):
        with pytest.raises(ValidationError):
            MotionRequest.model_validate(wrong)
