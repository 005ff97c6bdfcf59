"""The driver's refusals, in this process on a router of the test's own: a capture before any arm state,
a recording that is not there, and settings that name no camera or no stream it has."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pydantic import ValidationError

from schemas import endpoints
from schemas.arm import CameraInfoQuery, CaptureRequest
from schemas.settings import RealsenseSettings
from services.realsense.service import setup
from sonrt.bus import RequestFailed, ServiceNode, open_session


@contextmanager
def driver(endpoint: str, playback: Path, monkeypatch) -> Iterator[ServiceNode]:
    """The driver's setup on a node of its own; yields an asker's node in the same cell."""
    monkeypatch.setenv("SONRT_REALSENSE_PLAYBACK", str(playback))
    served = ServiceNode("realsense", session=open_session(connect=[endpoint]), cell="noarm")
    asker = ServiceNode("asker", session=open_session(connect=[endpoint]), cell="noarm")
    cleanup = setup(served)
    try:
        yield asker
    finally:
        asker.close()
        served.close()
        cleanup()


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
