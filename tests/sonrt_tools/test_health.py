"""`python -m sonrt_tools.health` (what every compose healthcheck runs) against a real router: a service whose
token is there is alive, one whose token is not is missing, and no router is a failure with the reason."""

from __future__ import annotations

import os
import subprocess
import sys

from schemas.keys import Keys
from sonrt.bus import open_session
from tests.conftest import free_tcp_endpoint

CELL = "healthtest"


def health(endpoint: str, *services: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, SONRT_ZENOH_CONNECT=endpoint, SONRT_CELL=CELL)
    return subprocess.run(
        [sys.executable, "-m", "sonrt_tools.health", "--timeout", "3", *services],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )


def test_named_services_are_alive_or_missing_by_their_tokens(router_endpoint):
    session = open_session(connect=[router_endpoint])
    try:
        token = session.liveliness().declare_token(Keys(CELL).alive("sorter"))
        alive = health(router_endpoint, "sorter")
        assert alive.returncode == 0 and alive.stdout.split() == ["sorter", "alive"]
        missing = health(router_endpoint, "sorter", "motion")
        assert missing.returncode == 1 and "motion      MISSING" in missing.stdout
        token.undeclare()
    finally:
        session.close()


def test_no_router_is_a_failure_with_the_reason():
    result = health(free_tcp_endpoint())
    assert result.returncode == 1 and "cannot open a zenoh client session" in result.stderr
