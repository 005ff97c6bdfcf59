"""The executive's REST client: events parsed from a server-sent stream, keep-alive pings skipped, and
the executive's refusals raised with its reason (the stream here is canned bytes: the parsing is the unit)."""

import httpx
import pytest

from schemas.executive import JobEvent
from sonrt_tools.client import ApiRefused, job_events, start

EVENT = JobEvent(
    job_id="j1",
    seq=0,
    kind="transition",
    from_phase="queued",
    to_phase="scanning",
    state="running",
    reason="job started",
    time=1.0,
    moves_done=0,
    moves_planned=0,
)


def client(handler) -> httpx.Client:
    return httpx.Client(transport=httpx.MockTransport(handler), base_url="http://executive")


def test_events_are_parsed_and_pings_skipped():
    body = f": ping - 2026-12-16\n\nid: 0\nevent: transition\ndata: {EVENT.model_dump_json()}\n\n: ping\n\n"
    stream = client(lambda request: httpx.Response(200, headers={"content-type": "text/event-stream"}, text=body))
    assert list(job_events(stream, "j1")) == [EVENT]


def test_a_refused_job_raises_with_the_executives_reason():
    refusing = client(lambda request: httpx.Response(409, json={"error": "job abc is still active"}))
    with pytest.raises(ApiRefused, match="409: job abc is still active") as refused:
        start(refusing, "/sort", {})
    assert refused.value.status == 409
