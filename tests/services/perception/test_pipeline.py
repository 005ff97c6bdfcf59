import numpy as np
import pytest

from schemas.arm import CameraFrame
from services.perception.pipeline import Perception, frame_arrays
from services.perception.slots import slot_center


@pytest.fixture(scope="module")
def perception(cell, colors):
    return Perception(cell, colors)


def test_books_are_located_at_their_centers_not_their_front_faces(perception, render_front, cell):
    view = render_front({0: "R", 1: "G", 2: "B"}, row=0)
    result = perception.detect(view.rgb, view.depth, view.intrinsics, view.pose)
    by_class = {d.cls: np.array(d.position_base) for d in result.detections}
    assert sorted(by_class) == ["B", "G", "R"]
    for slot, cls in enumerate("RGB"):
        # pixel-rounding of the synthetic rectangle is the only error: well under a millimeter or two
        assert np.linalg.norm(by_class[cls] - slot_center(cell, slot, cls)) < 0.002


def test_holes_in_depth_do_not_move_the_estimate(perception, render_front, cell):
    view = render_front({4: "B"}, row=1)
    rng = np.random.default_rng(3)
    depth = view.depth.copy()
    depth[rng.random(depth.shape) < 0.3] = 0.0  # 30% of the pixels lost
    result = perception.detect(view.rgb, depth, view.intrinsics, view.pose)
    (det,) = result.detections
    assert np.linalg.norm(np.array(det.position_base) - slot_center(cell, 4, "B")) < 0.002
    assert 0.6 < det.confidence < 0.75  # the valid-depth share shows in the confidence


def test_a_blob_without_any_depth_is_not_reported(perception, render_front):
    view = render_front({0: "R"}, row=0)
    result = perception.detect(view.rgb, np.zeros_like(view.depth), view.intrinsics, view.pose)
    assert result.detections == []


def test_scan_of_a_row_gives_tokens_and_flags_an_unknown_object(perception, render_front):
    view = render_front({3: "G", 4: "unknown"}, row=1)
    result = perception.detect(view.rgb, view.depth, view.intrinsics, view.pose)
    scan = perception.scan_rows(result, view.depth, view.intrinsics, rows=[1])
    assert scan.tokens == {3: "G", 4: None, 5: None}
    assert [(a.kind, a.slot) for a in scan.anomalies] == [("unknown_occupied", 4)]


def test_scan_of_an_empty_row_sees_nothing(perception, render_front):
    view = render_front({}, row=0)
    result = perception.detect(view.rgb, view.depth, view.intrinsics, view.pose)
    scan = perception.scan_rows(result, view.depth, view.intrinsics, rows=[0])
    assert scan.tokens == {0: None, 1: None, 2: None} and scan.anomalies == []


def test_a_misaligned_depth_image_is_a_clear_error(perception, render_front):
    view = render_front({}, row=0)
    with pytest.raises(ValueError, match="480 x 640"):
        perception.detect(view.rgb, view.depth[:, :320], view.intrinsics, view.pose)


def test_frame_bytes_decode_to_aligned_arrays(render_front):
    view = render_front({0: "R"}, row=0)
    frame = CameraFrame(
        intrinsics=view.intrinsics,
        rgb=view.rgb.tobytes(),
        depth=view.depth.tobytes(),
        q=[0.0] * 7,
        sim_time=0.0,
        frame_period_s=1 / 30,
        exposure_s=0.01,
    )
    rgb, depth = frame_arrays(frame)
    assert np.array_equal(rgb, view.rgb) and np.array_equal(depth, view.depth)


def test_two_touching_books_of_one_class_are_split_and_reported_in_one_slot(perception, render_front, cell):
    thickness = cell.books[0].size[0]
    view = render_front({0: "R", 6: "R"}, row=0, offsets={0: -thickness / 2}, extra_at={6: (0, thickness / 2)})
    result = perception.detect(view.rgb, view.depth, view.intrinsics, view.pose)
    assert len(result.segmentation.blobs) == 1  # one wide red region
    ys = sorted(d.position_base[1] for d in result.detections)
    slot_y = cell.shelf.slot_floor(0)[1]
    assert ys == pytest.approx([slot_y - thickness / 2, slot_y + thickness / 2], abs=0.002)
    scan = perception.scan_rows(result, view.depth, view.intrinsics, rows=[0])
    assert [(a.kind, a.slot) for a in scan.anomalies] == [("two_in_slot", 0)]


def test_a_book_pushed_between_two_slots_is_reported_through_the_whole_pipeline(perception, render_front, cell):
    view = render_front({4: "G"}, row=1, offsets={4: cell.shelf.slot_pitch / 2})
    result = perception.detect(view.rgb, view.depth, view.intrinsics, view.pose)
    scan = perception.scan_rows(result, view.depth, view.intrinsics, rows=[1])
    assert scan.tokens == {3: None, 4: None, 5: None}
    assert [a.kind for a in scan.anomalies] == ["between_slots"]
