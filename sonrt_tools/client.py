"""A client of the executive's REST API: start jobs, follow their server-sent events, read their records.

One way for every client (the `sonrt sort` and `sonrt calibrate` commands, the demo, the evaluation,
the benchmarks and the tests): events are parsed by httpx-sse, bodies validated against `schemas/`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from typing import Any, TextIO

import httpx
from httpx_sse import connect_sse

from schemas.executive import JobEvent, JobRecord
from schemas.settings import ClientSettings
from sonrt.credentials import client_token


def default_url() -> str:
    """`SONRT_API_URL`, else the executive on this host at `SONRT_API_PORT`."""
    return ClientSettings().url


def api_client(url: str | None = None, timeout_s: float = 30.0, token: str | None = None) -> httpx.Client:
    """An HTTP client of the executive presenting a bearer token: `token`, else this host's
    (sonrt.credentials.client_token: SONRT_API_TOKEN, its file, or the one the executive made here)."""
    token = token if token is not None else client_token()
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    return httpx.Client(base_url=url or default_url(), timeout=timeout_s, headers=headers)


class ApiRefused(RuntimeError):
    """The executive answered a request with an error status; the message is its `error`."""

    def __init__(self, status: int, message: str):
        super().__init__(f"{status}: {message}")
        self.status, self.message = status, message


def error_of(answer: httpx.Response) -> str:
    try:
        body: Any = answer.json()
    except ValueError:
        return answer.text
    if isinstance(body, dict) and body.get("error"):
        return body["error"]
    return json.dumps(body)


def start(client: httpx.Client, path: str, body: dict | None = None) -> str:
    """POST a job (`/sort`, `/calibrate`); its id, or ApiRefused with the executive's reason."""
    answer = client.post(path, json=body or {})
    if answer.status_code != 202:
        raise ApiRefused(answer.status_code, error_of(answer))
    return answer.json()["job_id"]


def job_events(
    client: httpx.Client, job_id: str, read_timeout_s: float | None = None, after_seq: int | None = None
) -> Iterator[JobEvent]:
    """The job's events as they happen (those after `after_seq`, if given), until its stream ends (the job ended)."""
    timeout = httpx.Timeout(10.0, read=read_timeout_s)
    # Last-Event-ID is the seq of an event received: none yet (-1) is no header
    headers = {} if after_seq is None or after_seq < 0 else {"Last-Event-ID": str(after_seq)}
    with connect_sse(client, "GET", f"/jobs/{job_id}/events", timeout=timeout, headers=headers) as source:
        source.response.raise_for_status()
        for event in source.iter_sse():
            if event.data:  # keep-alive pings carry none
                yield JobEvent.model_validate_json(event.data)


def talk(command: str, url: str, timeout_s: float, err: TextIO, work: Callable[[httpx.Client], int]) -> int:
    """A command's conversation with the executive (`work`, given a client), its exit code; a refusal
    is exit code 2 (the request) or 1 (the cell), an executive that cannot be reached 1."""
    try:
        with api_client(url, timeout_s) as client:
            return work(client)
    except ApiRefused as exc:
        print(f"sonrt {command}: {exc}", file=err)
        return 2 if 400 <= exc.status < 500 else 1
    except httpx.HTTPError as exc:
        print(f"sonrt {command}: cannot talk to the executive at {url}: {exc}", file=err)
        return 1


def job(client: httpx.Client, job_id: str) -> JobRecord:
    answer = client.get(f"/jobs/{job_id}")
    answer.raise_for_status()
    return JobRecord.model_validate(answer.json())


def recording(client: httpx.Client, job_id: str, wait_s: float = 20.0) -> httpx.Response:
    """GET a job's recording; while the recorder is still writing it (409, for 2 s after the job's last
    event), ask again after the Retry-After the API gives, up to `wait_s`."""
    deadline = time.monotonic() + wait_s
    answer = client.get(f"/jobs/{job_id}/recording")
    while answer.status_code == 409 and "retry-after" in answer.headers and time.monotonic() < deadline:
        time.sleep(float(answer.headers["retry-after"]))  # the server's own pacing, not a guess
        answer = client.get(f"/jobs/{job_id}/recording")
    return answer
