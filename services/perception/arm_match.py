"""The joint state at a frame's time: the arm's states as they stream (`arm/state`, 50 Hz or more), the
latest few hundred kept, interpolated at the frame's stamp. Pure: no bus here (services/perception/service.py
feeds it and waits on it).

A state's time in the host clock is its `sim_time + host_offset` (a real arm's controller clock is its
own; a simulator's is the cell's, offset 0); a frame's stamp is in the host clock too.
"""

from __future__ import annotations

import bisect
import collections
import threading
from dataclasses import dataclass

import numpy as np

from schemas.arm import ArmState
from schemas.perception import ArmMatch

# The states kept: the latest this many to arrive (5 s of a 100 Hz stream, 0.5 s of a 1 kHz one), a
# capture being matched well within that. By arrival, not by time: one state stamped far in the future
# (a faulty publisher) would otherwise push every true one out.
KEPT = 500
# The states around a stamp may be at most this far apart: beyond it the arm's stream had a gap, and a
# match across it would guess (the contract promises a state every 20 ms), unless the arm stood still
# across it (STILL_RAD: the states the bus dropped under load were all the same).
MAX_GAP_S = 0.1
STILL_RAD = 1e-4


class NoMatch(LookupError):
    """No two states around the frame's stamp: why, for the error reply."""


@dataclass(frozen=True, eq=False)  # compared by identity: two states may be equal
class _State:
    time: float
    q: np.ndarray
    dq: np.ndarray | None


class ArmHistory:
    """The arm's recent states in time order (thread-safe: the bus adds, a scan waits and matches)."""

    def __init__(self, kept: int = KEPT):
        self._arrivals: collections.deque[_State] = collections.deque(maxlen=kept)
        self._times: list[float] = []  # the kept states' times, in time order
        self._states: list[_State] = []
        self._changed = threading.Condition()

    def add(self, state: ArmState) -> None:
        time = state.sim_time + state.host_offset
        q = np.asarray(state.q, dtype=float)
        if not (np.isfinite(time) and np.all(np.isfinite(q))):
            return  # no time or no pose to match to
        dq = np.asarray(state.dq, dtype=float)
        entry = _State(time, q, dq if np.all(np.isfinite(dq)) else None)
        with self._changed:
            if len(self._arrivals) == self._arrivals.maxlen:
                gone = self._arrivals[0]
                at = bisect.bisect_left(self._times, gone.time)
                while self._states[at] is not gone:
                    at += 1
                del self._times[at], self._states[at]
            self._arrivals.append(entry)
            at = bisect.bisect_right(self._times, time)  # in order, even if the bus delivered one late
            self._times.insert(at, time)
            self._states.insert(at, entry)
            self._changed.notify_all()

    def match(self, stamp: float, wait_s: float = 0.0) -> ArmMatch:
        """The joint state at `stamp`, waiting up to `wait_s` for a state after it (the arm's next state may
        arrive after the frame); NoMatch when there is none to interpolate from."""
        with self._changed:
            self._changed.wait_for(lambda: bool(self._times) and self._times[-1] >= stamp, wait_s)
            if not self._times:
                raise NoMatch("no arm state has arrived")
            newest, oldest = self._times[-1], self._times[0]
            if stamp > newest:
                raise NoMatch(f"no arm state after the frame's time: the newest is {stamp - newest:.3f} s before it")
            if stamp < oldest:
                raise NoMatch(f"the frame's time is {oldest - stamp:.3f} s before the oldest arm state kept")
            after = bisect.bisect_left(self._times, stamp)
            later = self._states[after]
            earlier = self._states[after - 1] if after > 0 else later
        gap = later.time - earlier.time
        moved = float(np.max(np.abs(later.q - earlier.q)))
        if gap > MAX_GAP_S and moved > STILL_RAD:
            raise NoMatch(
                f"the arm's states around the frame's time are {gap:.3f} s apart (at most {MAX_GAP_S:g}) "
                f"and {moved:.4f} rad different"
            )
        share = (stamp - earlier.time) / gap if gap > 0 else 0.0
        q = earlier.q + share * (later.q - earlier.q)
        dq = None
        if earlier.dq is not None and later.dq is not None:
            dq = (earlier.dq + share * (later.dq - earlier.dq)).tolist()
        return ArmMatch(q=q.tolist(), gap_s=gap, moved_rad=moved, dq=dq)
