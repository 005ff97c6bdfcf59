"""The Franka driver against franky-sim: the simulator, a router and `sonrt run franka`, as real processes.

`python -m tests.services.franka.sim_cell` holds one up until Ctrl-C and prints the contract suite's
options for it (`pytest tests/contract/arm --arm-cell ... --arm-connect ...`)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from schemas.keys import Keys
from sonrt.bus import ServiceNode, open_session
from sonrt.bus.liveliness import wait_for_services
from sonrt_tools.launcher import die_with_parent
from sonrt_tools.signals import stop_on_signals
from tests.cell import cell_config_with

FRANKY_SIM = Path(sys.executable).parent / "franky-sim"
ROBOT_PORT = 1337  # franky-sim's fixed ports: each server takes a loopback address of its own
START_TIMEOUT_S = 60.0
# franky-sim's servo lags its command by ~0.1 s of motion (31.8 mrad at 0.31 rad/s): far more than an FR3's,
# so the contract's 0.02 rad reflex would stop every motion; the driver's reflex is tested with the pure loop.
SIM_LAG_LIMIT = "0.3"


def free_loopback() -> str:
    """A loopback address (127.0.0.N) whose franky-sim ports are free."""
    for n in range(10, 250):
        host = f"127.0.0.{n}"
        with socket.socket() as sock:
            try:
                sock.bind((host, ROBOT_PORT))
            except OSError:
                continue
            return host
    raise RuntimeError("no loopback address with a free port 1337")


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def _listening(host: str, port: int) -> bool:
    with socket.socket() as sock:
        return sock.connect_ex((host, port)) == 0


def _stop(process: subprocess.Popen, sig: int = signal.SIGINT) -> None:
    if process.poll() is None:
        process.send_signal(sig)
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


class FrankySim:
    """One franky-sim server on `host`, which a test may kill and start again."""

    def __init__(self, host: str):
        self.host = host
        self.process: subprocess.Popen | None = None

    def start(self) -> None:
        env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL")}
        self.process = subprocess.Popen(
            [str(FRANKY_SIM), "--simulator", "mujoco", "--hostname", self.host],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
            preexec_fn=die_with_parent,
        )
        deadline = time.monotonic() + START_TIMEOUT_S
        while not _listening(self.host, ROBOT_PORT):
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"franky-sim did not start on {self.host} (exit {self.process.poll()})")
            time.sleep(0.1)  # polling a port: no event to wait on

    def kill(self) -> None:
        if self.process is not None:
            self.process.kill()
            self.process.wait()

    def stop(self) -> None:
        if self.process is not None:
            _stop(self.process, signal.SIGTERM)


@dataclass
class SimCell:
    cell: str
    endpoint: str
    sim: FrankySim
    driver: subprocess.Popen
    node: ServiceNode


@contextlib.contextmanager
def franka_on_franky_sim(cell: str = "franka", log: Path | None = None) -> Iterator[SimCell]:
    """franky-sim, a router, and the driver on both; a client node on the cell (closed after)."""
    sim = FrankySim(free_loopback())
    endpoint = free_endpoint()
    with contextlib.ExitStack() as stack:
        sim.start()
        stack.callback(sim.stop)
        router = open_session("router", listen=[endpoint])
        stack.callback(router.close)
        config = cell_config_with(Path(stack.enter_context(tempfile.TemporaryDirectory())), robot="fr3")
        env = dict(
            os.environ,
            SONRT_CELL=cell,
            SONRT_CELL_CONFIG=str(config),
            SONRT_ZENOH_CONNECT=endpoint,
            SONRT_FRANKA_HOST=sim.host,
            SONRT_FRANKA_REALTIME="ignore",
            SONRT_FRANKA_LAG_LIMIT_RAD=SIM_LAG_LIMIT,
        )
        out = open(log, "w") if log is not None else subprocess.DEVNULL  # noqa: SIM115 (closed with the stack)
        driver = subprocess.Popen(
            [sys.executable, "-m", "sonrt_tools.cli", "run", "franka"],
            env=env,
            stdout=out,
            stderr=out,
            preexec_fn=die_with_parent,
        )
        stack.callback(_stop, driver)
        node = ServiceNode("franka-test", session=open_session(connect=[endpoint]), cell=cell)
        stack.callback(node.close)
        missing = wait_for_services(node.session, Keys(cell), {"arm"}, START_TIMEOUT_S)
        if missing:
            raise RuntimeError(f"the driver did not come up (exit {driver.poll()})")
        yield SimCell(cell, endpoint, sim, driver, node)


def main() -> None:
    stop = threading.Event()
    stop_on_signals(stop)
    log = Path(tempfile.mkdtemp(prefix="sonrt-franka-")) / "driver.log"
    with franka_on_franky_sim(log=log) as up:
        print(f"the driver's log: {log}", flush=True)
        print(f"pytest tests/contract/arm --arm-cell {up.cell} --arm-connect {up.endpoint}", flush=True)
        stop.wait()


if __name__ == "__main__":
    main()
