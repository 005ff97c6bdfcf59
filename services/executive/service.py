"""The executive on the bus: the job runner over the Zenoh cell, the REST API on SONRT_API_PORT.

Settings (environment):
- SONRT_API_HOST (default 127.0.0.1; 0.0.0.0 in a container), SONRT_API_PORT (default 8080);
- SONRT_EXECUTIVE_DB: the SQLite job history (default ~/.sonrt/executive.sqlite3);
- SONRT_DEPENDENCY_TIMEOUT_S: how long a job waits, paused, for a lost service (default 30);
- SONRT_ON_DRIFT: what a drift alarm does, `recalibrate` (default) or `fail`;
- SONRT_CALIBRATION: the camera calibration file (default ~/.sonrt/calibration-<cell>.json).
Job events go out on `Keys.executive_events` as well as on the API's SSE stream.
"""

from __future__ import annotations

import os
from typing import Callable, get_args

from schemas.calibration import CalibrationChanged
from services.executive.api import create_app
from services.executive.calibration_keeper import CalibrationKeeper
from services.executive.job import DriftPolicy, Policy
from services.executive.runner import JobRunner
from services.executive.server import ApiServer
from services.executive.store import JobStore
from services.executive.zenoh_cell import DEPENDENCIES, ZenohCell
from sonrt.config import load_cell_config


def api_address() -> tuple[str, int]:
    return os.environ.get("SONRT_API_HOST", "127.0.0.1"), int(os.environ.get("SONRT_API_PORT", "8080"))


def setup(node) -> Callable[[], None]:
    config = load_cell_config()
    on_drift = os.environ.get("SONRT_ON_DRIFT", Policy.on_drift)
    if on_drift not in get_args(DriftPolicy):
        raise ValueError(f"SONRT_ON_DRIFT must be one of {', '.join(get_args(DriftPolicy))}, not {on_drift!r}")
    policy = Policy(
        dependency_timeout_s=float(os.environ.get("SONRT_DEPENDENCY_TIMEOUT_S", Policy.dependency_timeout_s)),
        on_drift=on_drift,
    )
    cell = ZenohCell(node, config)
    store = JobStore()
    events = node.publisher(node.keys.executive_events)
    changes = node.publisher(node.keys.calibration_changes, lossless=True)
    keeper = CalibrationKeeper(node.keys.cell, config.camera, changes.put)
    runner = JobRunner(cell, config, store, DEPENDENCIES, publish=events.put, policy=policy, keeper=keeper)
    host, port = api_address()
    server = ApiServer(create_app(runner), host, port).start()
    node.log.info("REST API on %s (docs at /docs), jobs in %s, calibration %s", server.url, store.path, keeper.path)

    def cleanup() -> None:
        server.stop()
        runner.close()
        cell.close()
        store.close()

    return cleanup
