"""Perception as a user runs it: `sonrt up sim_arm perception`, scanned over Zenoh as the executive does.

A cell of its own, not the one the end-to-end tests share: perception keeps every row it has seen (a scan
updates the rows it names) and nothing on the bus clears that, while the first test checks a first scan."""

from __future__ import annotations

import threading

import cv2
import numpy as np
import pytest

from schemas.arm import ArmState, ExecuteReply
from schemas.keys import Keys
from schemas.perception import (
    Detections,
    RowFrameReply,
    RowFrameRequest,
    ScanRequest,
    SegmentationMasks,
    ShelfQuery,
    ShelfState,
)
from schemas.sim import LayoutReply, SimReset
from services.motion.trajectory import Limits, joint_motion
from sonrt.bus import RequestFailed, decode, request
from sonrt.config import load_cell_config
from tests.conftest import running_cell

pytestmark = pytest.mark.e2e
CELL = "perceptiontest"
KEYS = Keys(CELL)


@pytest.fixture(scope="module")
def session():
    with running_cell(["sim_arm", "perception"], CELL) as session:
        yield session


def move_arm(session, q) -> None:
    state = latest_arm_state(session)
    motion = joint_motion([np.array(state.q), np.array(q)], Limits.official()).to_message()
    reply = request(session, KEYS.arm_execute, motion, ExecuteReply, timeout_s=30)
    assert reply.ok, reply.error


def latest_arm_state(session) -> ArmState:
    got: list[ArmState] = []
    arrived = threading.Event()

    def on_sample(sample):
        got.append(ArmState.model_validate_json(sample.payload.to_bytes()))
        arrived.set()

    subscriber = session.declare_subscriber(KEYS.arm_state, on_sample)
    try:
        assert arrived.wait(10), "no arm state published"
    finally:
        subscriber.undeclare()
    return got[-1]


def test_a_two_view_scan_gives_the_layout_and_publishes_detections(session):
    cell = load_cell_config()
    layout = ["B", None, "R", None, "G", None]
    assert request(session, KEYS.sim_reset, SimReset(layout=layout), LayoutReply).layout == layout
    published: list[Detections] = []
    masks: list[SegmentationMasks] = []
    subscribers = [
        session.declare_subscriber(
            KEYS.perception_detections, lambda s: published.append(Detections.model_validate_json(s.payload.to_bytes()))
        ),
        session.declare_subscriber(
            KEYS.perception_masks,
            lambda s: masks.append(decode(s.payload.to_bytes(), str(s.encoding), SegmentationMasks)),
        ),
    ]
    try:
        move_arm(session, cell.poses.views[0])
        half = request(session, KEYS.perception_scan, ScanRequest(rows=[0]), ShelfState, timeout_s=20)
        assert half.slots[:3] == layout[:3] and half.rows_scanned == [0] and not half.ok
        move_arm(session, cell.poses.views[1])
        state = request(session, KEYS.perception_scan, ScanRequest(rows=[1]), ShelfState, timeout_s=20)
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()
    assert state.slots == layout and state.ok
    assert half.capture_s == state.capture_s == pytest.approx(1 / 30)  # one frame each, the arm at rest
    # the shelf as last scanned, without a capture (and so without its robot time)
    assert request(session, KEYS.perception_shelf, ShelfQuery(), ShelfState) == state.model_copy(
        update={"capture_s": 0.0}
    )
    assert len(published) == 2
    classes_in_view = {d.cls for d in published[0].detections}
    assert {"B", "R"} <= classes_in_view  # the top row's books, seen from the top view
    assert [m.frame_id for m in masks] == [d.frame_id for d in published]
    for seen, view in zip(published, cell.poses.views):  # the arm's states matched to each frame's stamp
        match = seen.arm_match
        assert match is not None and 0 < match.gap_s <= 0.02 and match.moved_rad < 1e-3  # the arm stood still
        assert np.max(np.abs(np.array(match.q) - view)) < 0.01
    labels = np.frombuffer(masks[0].labels, np.uint8).reshape(masks[0].height, masks[0].width)
    for detection in published[0].detections:  # each blob centroid lies on its class's label
        u, v = (int(round(c)) for c in detection.pixel)
        assert masks[0].classes[labels[v, u] - 1] == detection.cls


def test_a_bad_scan_request_gets_an_error_and_the_service_lives_on(session):
    with pytest.raises(RequestFailed) as err:
        request(session, KEYS.perception_scan, ScanRequest(rows=[7]), ShelfState)
    assert err.value.kind == "invalid_request" and "rows [7]" in err.value.message
    replies = list(session.get(KEYS.perception_scan, payload=b'{"rows": "top"}', timeout=5))
    assert len(replies) == 1 and replies[0].err is not None
    assert request(session, KEYS.perception_shelf, ShelfQuery(), ShelfState).slots is not None


def test_each_scanned_rows_latest_frame_is_served_drawn_as_jpeg(session):
    """After the scans above: each row's frame is the one the shelf state says it was last seen in, with its
    detections; a row the shelf lacks is refused with a reason."""
    state = request(session, KEYS.perception_shelf, ShelfQuery(), ShelfState)
    for row in (0, 1):
        reply = request(session, KEYS.perception_frame, RowFrameRequest(row=row), RowFrameReply, timeout_s=10)
        assert reply.seen and reply.frame_id == state.frame_ids[row] and reply.media_type == "image/jpeg"
        image = cv2.imdecode(np.frombuffer(reply.image, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (reply.height, reply.width, 3) == (480, 640, 3)
        assert reply.detections, f"row {row}'s frame has no detections"
    again = request(session, KEYS.perception_frame, RowFrameRequest(row=0), RowFrameReply, timeout_s=10)
    assert (
        again.image == request(session, KEYS.perception_frame, RowFrameRequest(row=0), RowFrameReply).image
    )  # drawn once, kept
    with pytest.raises(RequestFailed) as err:
        request(session, KEYS.perception_frame, RowFrameRequest(row=2), RowFrameReply)
    assert err.value.kind == "invalid_request" and "row 2 outside 0..1" in err.value.message
