"""`sonrt demo`: the main job. Start the whole cell, put the books in a random layout, sort, print the result.

The layout comes from a seed (printed, so a run can be repeated with --seed); the sort is a real job
posted to the executive's REST API and followed live, as `sonrt sort` does.
"""

from __future__ import annotations

import secrets
import sys

import httpx

from schemas.executive import JobRecord
from schemas.sim import LayoutReply, SimReset
from schemas.common import parse_shelf, shelf_text
from sonrt.commands.sort import follow, result_text
from sonrt.bus import RequestFailed, request
from sonrt.client import default_url
from sonrt.launcher import Cell
from sonrt.runner import available_services


def demo(seed: int | None, target: str | None, endpoint: str, out=sys.stdout) -> int:
    seed = secrets.randbelow(10_000) if seed is None else seed
    api = default_url()
    body = {"target": parse_shelf(target)} if target else {}
    cell = Cell(available_services(), endpoint)
    cell.say(f"sonrt demo: seed {seed}; starting the cell on {endpoint}")
    try:
        cell.start()
        if not cell.wait_ready():
            return 1
        layout = request(cell.router, cell.keys.sim_reset, SimReset(seed=seed), LayoutReply, timeout_s=30).layout
        cell.say(f"sonrt demo: books placed at random: {shelf_text(layout)}")
        with httpx.Client(base_url=api, timeout=30.0) as client:
            answer = client.post("/sort", json=body)
            if answer.status_code != 202:
                cell.say(f"sonrt demo: the executive refused the job: {answer.status_code} {answer.text}")
                return 1
            job_id = answer.json()["job_id"]
            follow(client, job_id, out)
            job = JobRecord.model_validate(client.get(f"/jobs/{job_id}").json())
        cell.say(result_text(job))
        return 0 if job.state == "succeeded" else 1
    except (RequestFailed, httpx.HTTPError) as exc:
        cell.say(f"sonrt demo: {exc}")
        return 1
    finally:
        cell.stop()
