"""The operator's picture of a frame (overlay.py) on a real render: the simulated wrist camera at the top
row's view pose, the books outlined in their class colours, every detection marked and labelled, nothing
else of the image changed; and the JPEG the console is sent."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lab.scanning import move_to, view_poses
from schemas.arm import CaptureRequest
from schemas.perception import Detection
from schemas.settings import SimSettings
from services.perception.overlay import CROSS_PX, UNKNOWN_BGR, draw_detections, encode_jpeg
from services.perception.pipeline import Perception, frame_arrays
from services.sim_arm.simulator import Simulator

LAYOUT = ["B", "R", "G", None, None, None]


@pytest.fixture(scope="module")
def top_row(cell, colors):
    """(rgb, segmentation, detections) of a real render of the top row holding B, R, G."""
    sim = Simulator(cell, SimSettings.ideal())
    try:
        sim.reset(layout=LAYOUT)
        move_to(sim, view_poses(cell)[0])
        frame = sim.capture(CaptureRequest())
    finally:
        sim.close()
    result, _ = Perception(cell, colors).process(frame, rows=[0])
    rgb, _ = frame_arrays(frame)
    return rgb, result.segmentation, result.detections


def near(image: np.ndarray, bgr, tolerance: int = 40) -> np.ndarray:
    return np.all(np.abs(image.astype(int) - np.array(bgr)) <= tolerance, axis=-1)


def test_the_render_shows_the_three_books(top_row):
    _, _, detections = top_row
    assert sorted(d.cls for d in detections) == ["B", "G", "R"]


def test_each_class_is_outlined_in_its_display_colour(top_row, colors):
    rgb, segmentation, detections = top_row
    drawn = draw_detections(rgb, segmentation.masks, detections, colors)
    for cls, mask in segmentation.masks.items():
        contours, _ = cv2.findContours((mask > 0).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        outline = np.concatenate([c.reshape(-1, 2) for c in contours])
        colours = drawn[outline[:, 1], outline[:, 0]]
        share = near(colours, colors.classes[cls].display_bgr).mean()
        assert share > 0.8, f"{cls}: {share:.0%} of its outline is in its display colour"


def test_each_detection_is_marked_at_its_centre_and_labelled(top_row, colors):
    rgb, segmentation, detections = top_row
    drawn = draw_detections(rgb, segmentation.masks, detections, colors)
    for d in detections:
        u, v = (int(round(c)) for c in d.pixel)
        arm = drawn[v, u - CROSS_PX + 2 : u + CROSS_PX - 1]  # the cross's horizontal bar
        assert near(arm, colors.classes[d.cls].display_bgr, 10).mean() > 0.9, d.cls
        label = drawn[max(v - CROSS_PX - 14, 0) : v - CROSS_PX + 4, u + CROSS_PX : u + CROSS_PX + 70]
        assert (label >= 220).all(axis=-1).sum() > 40, f"no white label text beside the {d.cls} detection"


def test_nothing_but_the_outlines_and_marks_is_changed(top_row, colors):
    rgb, segmentation, detections = top_row
    before = rgb.copy()
    drawn = draw_detections(rgb, segmentation.masks, detections, colors)
    original = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    allowed = np.zeros(rgb.shape[:2], np.uint8)
    for mask in segmentation.masks.values():
        contours, _ = cv2.findContours((mask > 0).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(allowed, contours, -1, 1, 6)
    for d in detections:
        u, v = (int(round(c)) for c in d.pixel)
        allowed[max(v - CROSS_PX - 20, 0) : v + CROSS_PX + 3, max(u - CROSS_PX - 3, 0) : u + CROSS_PX + 110] = 1
    changed = np.any(drawn != original, axis=-1)
    assert changed.sum() > 500  # something was drawn
    assert not (changed & (allowed == 0)).any(), (
        f"{int((changed & (allowed == 0)).sum())} pixels changed away from any mark"
    )
    assert np.array_equal(rgb, before), "the input frame was drawn on"


def test_a_class_without_a_display_colour_is_drawn_in_amber(colors):
    rgb = np.full((120, 160, 3), 128, np.uint8)
    stranger = Detection(cls="Y", position_base=(0.6, 0.0, 0.9), pixel=(40.0, 60.0), area=500, confidence=0.5)
    drawn = draw_detections(rgb, {}, [stranger], colors)
    assert tuple(drawn[60, 40 + CROSS_PX - 3]) == UNKNOWN_BGR


def test_a_detection_outside_the_frame_is_skipped_and_a_wrong_mask_refused(colors):
    rgb = np.full((120, 160, 3), 128, np.uint8)
    outside = Detection(cls="R", position_base=(0.6, 0.0, 0.9), pixel=(400.0, 60.0), area=500, confidence=0.5)
    assert np.array_equal(draw_detections(rgb, {}, [outside], colors), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    with pytest.raises(ValueError, match="mask"):
        draw_detections(rgb, {"R": np.zeros((10, 10), np.uint8)}, [], colors)
    with pytest.raises(ValueError, match="RGB uint8"):
        draw_detections(rgb[..., 0], {}, [], colors)


def test_the_jpeg_decodes_to_the_drawn_frame(top_row, colors):
    rgb, segmentation, detections = top_row
    drawn = draw_detections(rgb, segmentation.masks, detections, colors)
    jpeg = encode_jpeg(drawn)
    decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == drawn.shape
    assert np.abs(decoded.astype(int) - drawn).mean() < 3.0
    assert 10_000 < len(jpeg) < 200_000, len(jpeg)
    print(f"overlay JPEG of a {drawn.shape[1]}x{drawn.shape[0]} frame: {len(jpeg) / 1024:.0f} KiB")
