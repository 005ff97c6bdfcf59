"""Telling from the gripper width the arm streams when the fingers start closing or opening, so the job
can say `grasping` or `placing` at the moment the hand does (pure: widths in, one callback out)."""

from __future__ import annotations

from collections.abc import Callable

FINGER_MOTION_M = 0.004  # a width change this large means the fingers are closing or opening


class FingerWatch:
    """Calls back once when the reported gripper width has moved FINGER_MOTION_M from its extreme
    in one direction (closing: below the widest seen; opening: above the narrowest seen)."""

    def __init__(self, closing: bool, callback: Callable[[], None]):
        self.closing, self.callback = closing, callback
        self.extreme: float | None = None
        self.fired = False

    def update(self, width: float) -> bool:
        """Take one width; True the one time the fingers are seen moving (call `callback` then)."""
        if self.fired:
            return False
        if self.extreme is None or (width > self.extreme if self.closing else width < self.extreme):
            self.extreme = width
        self.fired = (self.extreme - width if self.closing else width - self.extreme) >= FINGER_MOTION_M
        return self.fired
