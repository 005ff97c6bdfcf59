"""The ranked IK candidates of a grasp or place, kept for poses asked again.

A place into a slot asks the same poses every time (the slot's, for that book size); a pick follows the
perceived centroid, so it is found again only when the book is seen where it was (a retried grasp). The
key is each pose rounded to 0.1 mm and 1 mrad, with the book's size; each cell's planner has its own cache,
so the robot is that cell's. The candidates are not
yet collision-checked (every plan checks them against its own scene), so the scene is no part of the key;
the planner still drops everything on a change of calibration or config (`clear`).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

import numpy as np
import pinocchio as pin

V = TypeVar("V")
POSITION_STEP_M = 1e-4
ROTATION_STEP_RAD = 1e-3
ENTRIES = 512  # each a few candidates of 7 joints: a few hundred kB at most


def pose_key(pose: pin.SE3) -> tuple[int, ...]:
    """`pose` rounded: its translation to POSITION_STEP_M, its rotation vector to ROTATION_STEP_RAD."""
    position = np.round(pose.translation / POSITION_STEP_M)
    rotation = np.round(pin.log3(pose.rotation) / ROTATION_STEP_RAD)
    return tuple(int(v) for v in np.concatenate([position, rotation]))


class IkCache(Generic[V]):
    """A bounded map, least recently used out first, counting its hits and misses. Thread-safe (a cell's
    plans and executions are planned on threads of their own); a value is computed outside the lock."""

    def __init__(self, entries: int = ENTRIES):
        self._entries = entries
        self._lock = threading.Lock()
        self._kept: OrderedDict[Hashable, V] = OrderedDict()
        self.hits = self.misses = 0

    def get(self, key: Hashable, compute: Callable[[], V]) -> V:
        with self._lock:
            if key in self._kept:
                self.hits += 1
                self._kept.move_to_end(key)
                return self._kept[key]
            self.misses += 1
        value = compute()
        with self._lock:
            self._kept[key] = value
            if len(self._kept) > self._entries:
                self._kept.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._kept.clear()

    @property
    def hit_rate(self) -> float:
        asked = self.hits + self.misses
        return self.hits / asked if asked else 0.0
