"""The driver's refusals, in this process on a router of the test's own: a capture before any arm state,
a recording that is not there, and settings that name no camera or no stream it has."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from schemas import endpoints
from schemas.arm import CameraInfoQuery, CaptureRequest
from schemas.interface import Role
from schemas.settings import RealsenseSettings
from services.realsense.service import setup
from sonrt.bus import RequestFailed, ServiceNode, open_session
from tests.contract.conftest import await_role
from tests.services.realsense.conftest import StandInArm


@contextmanager
def driver(endpoint: str, playback: Path, monkeypatch, cell: str = "noarm") -> Iterator[ServiceNode]:
    """The driver's setup on a node of its own; yields an asker's node in the same cell."""
    monkeypatch.setenv("SONRT_REALSENSE_PLAYBACK", str(playback))
    served = ServiceNode("realsense", session=open_session(connect=[endpoint]), cell=cell, roles=(Role.CAMERA,))
    asker = ServiceNode("asker", session=open_session(connect=[endpoint]), cell=cell)
    cleanup = setup(served)
    served.declare_alive()  # as the runner does, once every key is served
    try:
        await_role(asker, Role.CAMERA)
        yield asker
    finally:
        asker.close()
        served.close()
        cleanup()


def _holes(asker: ServiceNode) -> float:
    """The share of a frame's pixels without depth (the first frame once the driver has the arm's state)."""
    deadline, frame = time.monotonic() + 10.0, None
    while frame is None:
        try:
            frame = asker.ask(endpoints.camera_capture, CaptureRequest())
        except RequestFailed as refused:  # until the stand-in arm's first state has reached the driver
            assert "arm state" in str(refused) and time.monotonic() < deadline, refused
    assert frame.depth is not None
    depth = np.frombuffer(frame.depth, "<f4")
    assert np.all(np.isfinite(depth)) and np.all(depth >= 0) and 0.05 < float(np.median(depth[depth > 0])) < 10
    return float(np.mean(depth == 0))


def test_librealsenses_filters_run_on_the_stream_and_fill_the_holes(router_endpoint, recording, monkeypatch):
    arm = StandInArm(ServiceNode("arm", session=open_session(connect=[router_endpoint]), cell="filtered"))
    try:
        with driver(router_endpoint, recording.path, monkeypatch, cell="filtered") as asker:
            unfiltered = _holes(asker)
        monkeypatch.setenv("SONRT_REALSENSE_FILTERS", "spatial,temporal,hole_filling")
        with driver(router_endpoint, recording.path, monkeypatch, cell="filtered") as asker:
            filtered = _holes(asker)
    finally:
        arm.stop()
    assert unfiltered > 0.001, "the simulated camera's depth has holes"
    assert filtered < unfiltered / 10, (filtered, unfiltered)


def test_a_capture_before_any_arm_state_is_refused_and_info_still_answers(router_endpoint, recording, monkeypatch):
    with driver(router_endpoint, recording.path, monkeypatch) as asker:
        with pytest.raises(RequestFailed) as refused:
            asker.ask(endpoints.camera_capture, CaptureRequest())
        assert refused.value.kind == "unavailable" and "arm state" in str(refused.value)
        assert asker.ask(endpoints.camera_info, CameraInfoQuery()).depth_scale > 0


def test_a_recording_that_is_not_there_is_unavailable_and_the_driver_serves(router_endpoint, tmp_path, monkeypatch):
    with driver(router_endpoint, tmp_path / "none.db3", monkeypatch) as asker:
        with pytest.raises(RequestFailed) as refused:
            asker.ask(endpoints.camera_info, CameraInfoQuery(), timeout_s=1.0)
        assert refused.value.kind == "unavailable" and "no recording at" in str(refused.value)


@pytest.mark.parametrize(
    "variables",
    [
        {"SONRT_REALSENSE_FPS": "25"},
        {"SONRT_REALSENSE_WIDTH": "wide"},
        {"SONRT_REALSENSE_FILTERS": "spatial,sharpen"},
        {"SONRT_REALSENSE_SERIAL": "123; rm"},
        {"SONRT_REALSENSE_SERIAL": "123456789012", "SONRT_REALSENSE_PLAYBACK": "/tmp/x.db3"},
    ],
    ids=["fps-not-a-streams", "width-not-a-number", "unknown-filter", "serial-not-a-serial", "serial-and-playback"],
)
def test_a_setting_that_names_no_camera_or_stream_is_refused(monkeypatch, variables):
    for name, value in variables.items():
        monkeypatch.setenv(name, value)
    with pytest.raises(ValidationError):
        RealsenseSettings()


def test_the_filters_are_read_comma_separated(monkeypatch):
    monkeypatch.setenv("SONRT_REALSENSE_FILTERS", "temporal, hole_filling")
    assert RealsenseSettings().filters == ["temporal", "hole_filling"]
