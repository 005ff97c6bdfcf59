import numpy as np
import pytest

from schemas.perception import Detection
from services.perception.slots import ShelfTracker, assign_slots, slot_center


def detection(cell, cls: str, slot: int, offset=(0.0, 0.0, 0.0)) -> Detection:
    p = slot_center(cell, slot, cls) + np.array(offset)
    return Detection(cls=cls, position_base=tuple(p), pixel=(0.0, 0.0), area=5000, confidence=0.9)


def test_slot_center_is_half_a_book_above_the_board(cell):
    floor = np.array(cell.shelf.slot_floor(4))
    assert slot_center(cell, 4, "R") == pytest.approx(floor + [0, 0, cell.books[0].size[2] / 2])


def test_each_detection_goes_to_the_nearest_slot(cell):
    dets = [detection(cell, "R", 2, (0.01, -0.02, 0.005)), detection(cell, "B", 0)]
    scan = assign_slots(dets, cell, rows=[0])
    assert scan.tokens == {0: "B", 1: None, 2: "R"} and scan.anomalies == []


def test_detections_of_another_row_are_left_to_that_rows_view(cell):
    scan = assign_slots([detection(cell, "G", 4)], cell, rows=[0])
    assert scan.tokens == {0: None, 1: None, 2: None} and scan.anomalies == []


def test_two_books_in_one_slot_are_reported_not_guessed(cell):
    dets = [detection(cell, "R", 1, (0, -0.02, 0)), detection(cell, "G", 1, (0, 0.02, 0))]
    scan = assign_slots(dets, cell, rows=[0])
    assert scan.tokens[1] is None
    (anomaly,) = scan.anomalies
    assert (anomaly.kind, anomaly.slot, sorted(anomaly.classes)) == ("two_in_slot", 1, ["G", "R"])


def test_a_book_between_two_slots_is_reported(cell):
    half_pitch = cell.shelf.slot_pitch / 2
    scan = assign_slots([detection(cell, "B", 3, (0, -half_pitch + 0.01, 0))], cell, rows=[1])
    assert scan.tokens == {3: None, 4: None, 5: None}
    (anomaly,) = scan.anomalies
    assert (anomaly.kind, anomaly.slot) == ("between_slots", 3)


def test_a_book_outside_the_shelf_is_reported(cell):
    scan = assign_slots([detection(cell, "R", 0, (-0.3, 0, 0))], cell, rows=[0])
    assert [a.kind for a in scan.anomalies] == ["outside_shelf"]


def test_an_object_of_no_known_color_is_reported_only_where_no_book_was_seen(cell):
    scan = assign_slots([detection(cell, "R", 0)], cell, rows=[0], unknown_occupied=[0, 2])
    assert scan.tokens == {0: "R", 1: None, 2: None}
    assert [(a.kind, a.slot) for a in scan.anomalies] == [("unknown_occupied", 2)]


def test_the_tracker_combines_two_views_into_six_tokens(cell):
    tracker = ShelfTracker(cell)
    assert not tracker.state().ok
    tracker.update(assign_slots([detection(cell, "R", 0)], cell, rows=[0]), frame_id=1)
    half = tracker.state()
    assert half.rows_scanned == [0] and not half.ok
    tracker.update(assign_slots([detection(cell, "G", 4), detection(cell, "B", 5)], cell, rows=[1]), frame_id=2)
    state = tracker.state()
    assert state.slots == ["R", None, None, None, "G", "B"]
    assert state.ok and state.frame_ids == {0: 1, 1: 2}


def test_a_rescan_of_a_row_replaces_its_tokens_and_anomalies(cell):
    tracker = ShelfTracker(cell)
    tracker.update(assign_slots([detection(cell, "R", 3), detection(cell, "G", 3, (0, 0.02, 0))], cell, [1]), 1)
    tracker.update(assign_slots([detection(cell, "B", 1)], cell, [0]), 2)
    assert [a.kind for a in tracker.state().anomalies] == ["two_in_slot"]
    tracker.update(assign_slots([detection(cell, "R", 3)], cell, [1]), 3)
    state = tracker.state()
    assert state.slots == [None, "B", None, "R", None, None] and state.anomalies == [] and state.ok


def test_an_unknown_row_is_refused(cell):
    with pytest.raises(ValueError, match="row 2"):
        ShelfTracker(cell).update(assign_slots([], cell, [2]), 1)
