"""The executive on the bus: the job runner over the Zenoh cell, the REST API on SONRT_API_PORT.

Settings: `schemas.settings.ExecutiveSettings` (the API's address, the job history, the job policy);
the calibration file is `CellSettings.calibration`. Job events go out on `Keys.executive_events` as well
as on the API's SSE stream; the fleet API reaches the same jobs on the bus (services.executive.bus_api).
"""

from __future__ import annotations

from collections.abc import Callable

from schemas import endpoints
from schemas.settings import ApiTokenSettings, ExecutiveSettings
from services.executive.api import create_app
from services.executive.bus_api import serve
from services.executive.calibration_keeper import CalibrationKeeper
from services.executive.recordings import BusRecordings
from services.executive.runner import JobRunner
from services.executive.store import JobStore
from services.executive.zenoh_cell import DEPENDENCIES, ZenohCell
from sonrt.api_server import ApiServer
from sonrt.config import load_cell_config
from sonrt.credentials import ApiTokens, token_source


def setup(node) -> Callable[[], None]:
    config, settings = load_cell_config(), ExecutiveSettings()
    policy = settings.policy
    cell = ZenohCell(node, strategy=policy.transfer_strategy, speed_factor=policy.speed_factor, config=config)
    store = JobStore(settings.job_db)
    events = node.publisher(endpoints.executive_events)
    changes = node.publisher(endpoints.calibration_changes)
    keeper = CalibrationKeeper(node.keys.cell, config.camera, changes.put)
    runner = JobRunner(cell, config, store, DEPENDENCIES, publish=events.put, policy=policy, keeper=keeper)
    token_settings = ApiTokenSettings()
    tokens = ApiTokens.for_server(token_settings)
    serve(node, runner, keeper)  # the same jobs on the bus, for the fleet API
    keeper.announce("the executive started")  # services up before it learn the mount in force
    server = ApiServer(
        create_app(runner, tokens, recordings=BusRecordings(node)), settings.api_host, settings.api_port
    ).start()
    node.log.info("REST API on %s (docs at /docs), jobs in %s, calibration %s", server.url, store.path, keeper.path)
    node.log.info(
        "REST API tokens: operator from %s, %s",
        token_source(token_settings),
        "a viewer token" if tokens.viewer is not None else "no viewer token",
    )

    def cleanup() -> None:
        server.stop()
        runner.close()
        cell.close()
        store.close()

    return cleanup
