"""Noticing a camera mount that has moved, from what every scan already sees: the books, against the
shelf's geometry. No board, no extra motion.

Every detected book is compared with the center of a book standing in the slot nearest to it
(`slots.assign_slots` measures the offsets). A book
a person or the robot set down a little off centre moves on its own; a camera whose mount is off moves
every perceived book by about the same amount (a translation of the camera shifts them all alike, a
rotation shifts them by its angle times the viewing distance). So the median offset of the books is
the signal, and it counts only when at least two books agree with it. A mount far enough off leaves no
row readable at all (books between slots, depth in empty slots that no color explains): that counts too.

The shift threshold was chosen from measured rates (`bench/drift.py`): see `SHIFT_THRESHOLD_M`.
"""

from __future__ import annotations

import numpy as np

from schemas.perception import Anomaly, BookOffset, MountCheck
from schemas.settings import PerceptionSettings, default

# The median shift above which the books are taken to show a mount error. bench/drift.py, 40 seeded
# layouts per error on renders with the sim's depth noise, color noise and lighting, books set down up to
# 4 mm off their slots' centers: clean shelves measured 0.8-4.1 mm (no alarm); a 5 mm mount error
# 4.6-8.0 mm (no alarm: it still sorts); 1 cm along any axis or 1 degree of pitch 8.1-13.6 mm (alarm in
# 38-40 of 40); 2 cm, or 2 degrees, 18-45 mm (alarm in 36-40 of 40; a roll alone, about the line of
# sight, shifts the middle book least).
SHIFT_THRESHOLD_M = default(PerceptionSettings, "drift_threshold_mm") / 1e3  # SONRT_PERCEPTION_DRIFT_THRESHOLD_MM
# A book agrees with the median shift when its own offset is this close to it.
AGREEMENT_M = 0.006
MIN_AGREEING = 2
# Anomalies that mean the row could not be read as "one known book per slot or empty".
UNREADABLE_KINDS = frozenset({"between_slots", "unknown_occupied", "two_in_slot"})


def unreadable(anomalies: list[Anomaly]) -> bool:
    return any(a.kind in UNREADABLE_KINDS for a in anomalies)


def mount_check(
    offsets: list[BookOffset], unreadable_rows: list[int], rows: int, threshold_m: float = SHIFT_THRESHOLD_M
) -> MountCheck:
    """The verdict on the books of the latest scan of every row (`unreadable_rows` among the `rows`)."""
    vectors = np.array([o.offset for o in offsets]).reshape(-1, 3)
    shift = np.median(vectors, axis=0) if len(vectors) else np.zeros(3)
    agreeing = (
        int(np.sum(np.linalg.norm(vectors - shift, axis=1) <= max(AGREEMENT_M, 0.3 * np.linalg.norm(shift))))
        if len(vectors)
        else 0
    )
    norm = float(np.linalg.norm(shift))
    shifted = norm > threshold_m and agreeing >= MIN_AGREEING
    no_row_readable = len(unreadable_rows) == rows
    shift_mm = tuple(float(v) for v in shift * 1e3)
    if shifted:
        detail = f"{agreeing} of {len(vectors)} books are shifted alike by {norm * 1e3:.1f} mm (threshold {threshold_m * 1e3:.0f} mm)"
    elif no_row_readable:
        detail = "no row of the shelf could be read"
    else:
        detail = f"median book offset {norm * 1e3:.1f} mm over {len(vectors)} books ({agreeing} agreeing)"
    return MountCheck(
        books=len(vectors),
        shift_mm=shift_mm,
        shift_norm_mm=norm * 1e3,
        agreeing=agreeing,
        unreadable_rows=sorted(unreadable_rows),
        shifted=shifted,
        unreadable=no_row_readable,
        detail=detail,
    )
