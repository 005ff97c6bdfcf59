"""Planning while moving: the place a pick will be followed by, planned while the pick runs.

A plan made ahead starts where the pick's plan ends, not where the arm will stand, so it is used only
when the next request is that very place (the same obstacles, book and row: the job's belief unchanged
since) and the arm stands within `START_TOLERANCE_RAD` of that start, the contract's "settled"
(docs/arm-contract.md). Anything else is planned anew, as without it. Pure: no threads, no bus.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.arm import SETTLED_RAD
from schemas.motion import MotionPlanReply, MotionRequest

START_TOLERANCE_RAD = SETTLED_RAD


@dataclass(frozen=True)
class PlannedAhead:
    request: MotionRequest  # the place expected next
    q_start: np.ndarray  # where the pick's plan ends
    plan: MotionPlanReply | None  # None: planning it failed (the request asked anew says why)


def usable(ahead: PlannedAhead, request: MotionRequest, q_now: np.ndarray) -> tuple[MotionPlanReply | None, str]:
    """`ahead`'s plan, if it is the plan `request` asks for with the arm at `q_now` (else None), and why not."""
    if ahead.plan is None:
        return None, "planning it ahead failed"
    if request.q_start is not None or request != ahead.request:
        return None, "another motion was asked for"
    off = float(np.max(np.abs(q_now - ahead.q_start)))
    if off > START_TOLERANCE_RAD:
        return None, f"the arm stands {off * 1e3:.1f} mrad from where the pick's plan ended"
    return ahead.plan, "the plan made during the pick"
