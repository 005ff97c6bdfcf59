"""`sonrt run SERVICE`: one service in the foreground against SONRT_ZENOH_CONNECT (no embedded router).

Each service module `services/<name>/service.py` defines `setup(node) -> cleanup | None` (SETUPS: the
table of them); the runner opens the node, calls setup, declares the liveliness token once everything is
declared, and closes it all on SIGINT/SIGTERM so the process never hangs at exit.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from schemas.config import DriversConfig
from schemas.endpoints import fleet_api_alive
from schemas.interface import Role
from schemas.keys import Keys
from schemas.settings import CellSettings, unknown_variables
from sonrt.bus import ServiceNode
from sonrt.config import load_cell_config
from sonrt_tools.signals import stop_on_signals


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

# The cell's service processes, in start order, and the roles each fills (schemas/endpoints.py): its
# liveliness tokens, and its user's rights on a secure router. In simulation one process is the arm, the
# camera and the simulator; a real cell runs a driver for each of the first two instead.
SERVICES = ("sim_arm", "perception", "sorter", "motion", "executive", "recorder")
ROLES_OF: dict[str, tuple[Role, ...]] = {
    "sim_arm": (Role.ARM, Role.CAMERA, Role.SIM),
    "perception": (Role.PERCEPTION,),
    "sorter": (Role.SORTER,),
    "motion": (Role.MOTION,),
    "executive": (Role.EXECUTIVE,),
    "recorder": (Role.RECORDER,),
    "franka": (Role.ARM,),  # the Franka driver (docs/hardware.md): the arm on a real cell, in place of sim_arm's
    "realsense": (Role.CAMERA,),  # a real cell's camera driver, in place of sim_arm's camera
    FLEET_API: (Role.FLEET_API,),
}
# The hardware drivers: each fills a device role of a real cell in place of sim_arm's (docs/hardware.md);
# `sonrt up` starts them where the cell config's `drivers` names them (`with_drivers`).
DRIVERS = ("franka", "realsense")
# A fleet runs these once per cell (the arm and camera, perception, the executive) ...
CELL_SERVICES = ("sim_arm", "perception", "executive")
# ... and these once for every cell, or as a pool (stateless given a cell's config; see sonrt.fleet).
SHARED_SERVICES = ("sorter", "motion", "recorder")


def with_drivers(services: Sequence[str], drivers: DriversConfig) -> list[str]:
    """`services` with sim_arm replaced by the processes the cell config names for its arm and camera."""
    return [name for service in services for name in (drivers.processes if service == "sim_arm" else (service,))]


def cell_processes(cell_config: str | Path | None, services: Sequence[str] = SERVICES) -> list[str]:
    """`services` as the cell of `cell_config` (default: SONRT_CELL_CONFIG, else the packaged one) runs
    them: with the drivers its config names. ValueError or OSError for a config that is not one."""
    return with_drivers(services, load_cell_config(cell_config).drivers)


def filled_roles(services: Sequence[str]) -> set[str]:
    """The roles `services` fill between them (their liveliness tokens' roles)."""
    return {role for service in services for role in ROLES_OF[service]}


def alive_tokens(service: str, cells: Sequence[str]) -> tuple[str, ...]:
    """The liveliness tokens `service` declares once it is up: one per role it fills, in each of `cells`
    (the fleet API's own, in none)."""
    if service == FLEET_API:
        return (fleet_api_alive.template,)
    return tuple(Keys(cell).alive(role) for cell in cells for role in ROLES_OF[service])


Setup = Callable[[ServiceNode], Callable[[], None] | None]  # a service's setup(node) -> cleanup | None


# Each service's setup, imported only when that service runs: each module pulls in its own stack
# (MuJoCo, Pinocchio, FastAPI, rerun), which the other services' processes need not load.
def _sim_arm() -> Setup:
    from services.sim_arm.service import setup

    return setup


def _perception() -> Setup:
    from services.perception.service import setup

    return setup


def _sorter() -> Setup:
    from services.sorter.service import setup

    return setup


def _motion() -> Setup:
    from services.motion.service import setup

    return setup


def _executive() -> Setup:
    from services.executive.service import setup

    return setup


def _recorder() -> Setup:
    from services.recorder.service import setup

    return setup


def _franka() -> Setup:
    from services.franka.service import setup

    return setup


def _realsense() -> Setup:
    from services.realsense.service import setup

    return setup


def _fleet() -> Setup:
    from services.fleet.service import setup

    return setup


# What `sonrt run NAME` starts: a cell's services in start order (schemas.keys.SERVICES), the hardware
# drivers, then the fleet API.
SETUPS: dict[str, Callable[[], Setup]] = {
    "sim_arm": _sim_arm,
    "perception": _perception,
    "sorter": _sorter,
    "motion": _motion,
    "executive": _executive,
    "recorder": _recorder,
    "franka": _franka,
    "realsense": _realsense,
    FLEET_API: _fleet,
}


def available_services() -> list[str]:
    """A cell's services, in start order."""
    return [name for name in SERVICES if name in SETUPS]


def runnable() -> list[str]:
    """What `sonrt run` starts: the cell's services, the hardware drivers and the fleet API."""
    return list(SETUPS)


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
    stop_on_signals(stop)
    setup = SETUPS[name]()
    node = ServiceNode(name, roles=ROLES_OF[name])
    cleanup = None
    try:
        cleanup = setup(node)
        node.declare_alive()
        log.info("ready%s", f" for cell(s) {', '.join(node.cells[:20])}" if node.cells else "")
        stop.wait()
        log.info("stopping")
        _exit_if_stuck(log, SHUTDOWN_GRACE_S)
        return 0
    finally:
        try:
            if cleanup is not None:
                cleanup()
        finally:
            node.close()
