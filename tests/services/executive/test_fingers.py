"""Telling from the streamed gripper width when the fingers start closing or opening."""

from services.executive.fingers import FingerWatch


def test_finger_watch_fires_once_when_the_fingers_start_closing_or_opening():
    closing = FingerWatch(closing=True, callback=lambda: None)
    # open (0.08), opening a little more, then closing on a 35 mm book
    assert [closing.update(w) for w in (0.078, 0.08, 0.079, 0.075, 0.05, 0.035)] == [
        False,
        False,
        False,
        True,
        False,
        False,
    ]
    opening = FingerWatch(closing=False, callback=lambda: None)
    assert [opening.update(w) for w in (0.035, 0.034, 0.036, 0.039, 0.06)] == [False, False, False, True, False]
