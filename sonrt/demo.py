"""`sonrt demo`: the main job. Start the whole cell, put the books in a random layout, sort, print the result.

The layout comes from a seed (printed, so a run can be repeated with --seed); the sort is a real job
posted to the executive's REST API and followed live, as `sonrt sort` does.
"""

from __future__ import annotations

import secrets
import sys

import httpx

from schemas.common import parse_shelf, shelf_text
from schemas.settings import SONRT_HOME
from schemas.sim import LayoutReply, SimReset
from sonrt.bus import RequestFailed, request
from sonrt.client import ApiRefused, job, start
from sonrt.commands.sort import follow, result_text
from sonrt.harness import CellNotReady, started_cell


def demo(seed: int | None, target: str | None, endpoint: str, out=sys.stdout) -> int:
    """The whole cell on the user's own files and settings (`sonrt up` on `endpoint`), one sort, stopped."""
    seed = secrets.randbelow(10_000) if seed is None else seed
    body = {"target": parse_shelf(target)} if target else {}

    def say(line: str) -> None:
        print(line, file=out, flush=True)

    say(f"sonrt demo: seed {seed}; starting the cell on {endpoint}")
    try:
        with started_cell(SONRT_HOME / "demo", fresh=False, endpoint=endpoint, echo=out) as cell:
            session = cell.session()
            try:
                layout = request(session, cell.keys.sim_reset, SimReset(seed=seed), LayoutReply, timeout_s=30).layout
            finally:
                session.close()
            say(f"sonrt demo: books placed at random: {shelf_text(layout)}")
            with cell.api_client() as client:
                job_id = start(client, "/sort", body)
                follow(client, job_id, out)
                record = job(client, job_id)
            say(result_text(record))
            say(f"sonrt demo: the services' logs are in {cell.log}")
        return 0 if record.state == "succeeded" else 1
    except ApiRefused as exc:
        say(f"sonrt demo: the executive refused the job: {exc}")
        return 1
    except (CellNotReady, RequestFailed, httpx.HTTPError) as exc:
        say(f"sonrt demo: {exc}")
        return 1
