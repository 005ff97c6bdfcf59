"""The fleet API on the bus (`sonrt run fleet`): the cells of the fleet file (SONRT_FLEET_CONFIG), their
state from the bus, the REST API on SONRT_FLEET_API_HOST:SONRT_FLEET_API_PORT. It declares the token
`sonrt/@fleet/api/alive` (no cell's: '@fleet' matches no cell wildcard)."""

from __future__ import annotations

from collections.abc import Callable

from schemas import endpoints
from schemas.settings import FleetSettings
from services.fleet.api import create_app
from services.fleet.link import EventHub, FleetLink
from services.fleet.state import FleetState
from sonrt.api_server import ApiServer
from sonrt.credentials import ApiTokens
from sonrt.fleet import load_fleet

ALIVE_TOKEN = endpoints.fleet_api_alive.template


def setup(node) -> Callable[[], None]:
    fleet, settings = load_fleet(), FleetSettings()
    link = FleetLink(node, FleetState(fleet.ids), EventHub())
    link.refresh()  # the cells' state before the first request
    server = ApiServer(create_app(link, ApiTokens.for_server()), settings.api_host, settings.api_port).start()
    node.cells = ()  # no cell's token: its own, once it serves
    token = node.session.liveliness().declare_token(ALIVE_TOKEN)
    node.log.info("fleet API on %s for %d cell(s): %s", server.url, len(fleet.ids), ", ".join(fleet.ids[:20]))

    def cleanup() -> None:
        token.undeclare()
        server.stop()
        link.close()

    return cleanup
