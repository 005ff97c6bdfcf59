"""`sonrt run SERVICE`: one service in the foreground against SONRT_ZENOH_CONNECT (no embedded router).

Each service module `services/<name>/service.py` defines `setup(node) -> cleanup | None`; the runner
opens the node, calls setup, declares the liveliness token once everything is declared, and closes
it all on SIGINT/SIGTERM so the process never hangs at exit.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import os
import signal
import sys
import threading

from schemas.keys import SERVICES
from schemas.settings import CellSettings, unknown_variables
from sonrt.bus import ServiceNode


def setup_logging(name: str) -> None:
    logging.basicConfig(
        level=CellSettings().log_level,
        format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    unknown = unknown_variables()
    if unknown:  # a misspelt setting would otherwise be silently ignored
        logging.getLogger(f"sonrt.{name}").warning(
            "unknown setting(s), ignored: %s (see `sonrt settings`)", ", ".join(unknown)
        )


SHUTDOWN_GRACE_S = 8.0  # within the launcher's 10 s for the whole cell


FLEET_API = "fleet"  # not a service of a cell: `sonrt up --cells` starts it beside them


def available_services() -> list[str]:
    """The services that have a service module, in start order."""
    return [name for name in SERVICES if importlib.util.find_spec(f"services.{name}.service") is not None]


def runnable() -> list[str]:
    """What `sonrt run` starts: the cell's services and the fleet API."""
    return [*available_services(), FLEET_API]


def service_command_modules() -> list:
    """The `services.<name>.commands` modules (each with `add_commands(subparsers)`): commands a service
    brings to the `sonrt` CLI. Found by name, as the services themselves are: sonrt imports no service."""
    return [
        importlib.import_module(f"services.{name}.commands")
        for name in SERVICES
        if importlib.util.find_spec(f"services.{name}.commands") is not None
    ]


def _exit_if_stuck(log: logging.Logger, grace_s: float) -> None:
    """A shutdown that waits on something gone (a request in flight, a dead router) must not keep the
    process alive: past `grace_s` it exits anyway, saying so."""

    def give_up() -> None:
        log.error("did not stop within %g s; exiting without a clean shutdown", grace_s)
        logging.shutdown()
        os._exit(1)

    timer = threading.Timer(grace_s, give_up)
    timer.daemon = True
    timer.start()


def run_service(name: str) -> int:
    setup_logging(name)
    log = logging.getLogger(f"sonrt.{name}")
    if name not in runnable():
        log.error("unknown service %r (available: %s)", name, ", ".join(runnable()))
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.set())
    module = importlib.import_module(f"services.{name}.service")
    node = ServiceNode(name)
    cleanup = None
    try:
        cleanup = module.setup(node)
        node.declare_alive()
        log.info("ready%s", f" for cell(s) {', '.join(node.cells[:20])}" if node.cells else "")
        while not stop.wait(0.5):  # wakes for signals; the Event is set by the handler
            pass
        log.info("stopping")
        _exit_if_stuck(log, SHUTDOWN_GRACE_S)
        return 0
    finally:
        try:
            if cleanup is not None:
                cleanup()
        finally:
            node.close()
