"""One way to start a whole cell from a program: `sonrt up` as a child process on free ports, as a user
starts it, with its job database, calibration and recordings in a folder of its own; ready when every
service's liveliness token is on its router (not when a line of text is printed); stopped as a user
stops it (SIGINT, then SIGKILL). The tests, the demo, the evaluation and the benchmarks all use it.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import httpx
import psutil
import zenoh

from schemas.fleet import FleetCell, FleetConfig
from schemas.keys import FLEET_API_TOKEN, Keys
from schemas.settings import ROUTER_ENDPOINT, BusSettings, ClientSettings
from sonrt.bus import EVERY_TOKEN, Liveliness, open_session
from sonrt.credentials import operator_token, settings_in
from sonrt.fleet import write_fleet
from sonrt.recordings import cell_recordings
from sonrt_tools.client import api_client
from sonrt_tools.launcher import die_with_parent
from sonrt_tools.runner import FLEET_API, alive_tokens, cell_processes
from sonrt_tools.secure import OPERATOR, client_config, init

READY_TIMEOUT_S = 300.0
STOP_TIMEOUT_S = 30.0


class CellNotReady(RuntimeError):
    """The cell did not come up: what it said, and where its log is."""


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@dataclass
class StartedCell:
    cell: str
    endpoint: str  # its router
    api: str  # the executive's REST API
    workdir: Path
    env: dict[str, str]  # what its services were started with
    process: subprocess.Popen
    log: Path
    services: tuple[str, ...]
    status: list[str] = field(default_factory=list)  # the launcher's status lines so far
    secure_dir: Path | None = None  # its bus credentials (sonrt_tools.secure), if it runs secure

    @property
    def zenoh_config(self) -> Path | None:
        """The operator's client config on a secure cell (this process is the cell's operator)."""
        return client_config(self.secure_dir, OPERATOR) if self.secure_dir is not None else None

    @property
    def keys(self) -> Keys:
        return Keys(self.cell)

    @property
    def recordings(self) -> Path:
        """The folder of this cell's recordings (the recorder's `<recordings dir>/<cell>/`)."""
        return cell_recordings(self.cell, Path(self.env.get("SONRT_RECORDINGS_DIR", "recordings")))

    def session(self) -> zenoh.Session:
        """A new client session on the cell's router, as its operator (the caller closes it)."""
        return open_session(connect=[self.endpoint], config_file=self.zenoh_config)

    @property
    def token(self) -> str | None:
        """The operator token of the cell's REST API (its executive made it on start, or it was given)."""
        return operator_token(settings_in(self.env))

    def api_client(self, timeout_s: float = 30.0) -> httpx.Client:
        """A REST client of the cell's executive with its operator token (the caller closes it)."""
        return api_client(self.api, timeout_s, token=self.token)

    def service_pid(self, name: str) -> int | None:
        """The process id of the launcher's child running service `name` now, or None."""
        return child_pid(self.process.pid, name)


@dataclass(frozen=True)
class RunningService:
    pid: int
    service: str
    env: dict[str, str]  # its SONRT_ settings (its cell, its pool share)


def launcher_children(launcher: int) -> list[RunningService]:
    """The services the launcher `launcher` runs now (its children running `sonrt run SERVICE ...`)."""
    found = []
    try:
        children = psutil.Process(launcher).children()
    except psutil.NoSuchProcess:
        return []
    for child in children:
        try:
            argv, environ = child.cmdline(), child.environ()
        except psutil.Error:  # it ended while we looked
            continue
        if argv[-2:-1] == ["run"]:  # `... sonrt run SERVICE`
            settings = {name: value for name, value in environ.items() if name.startswith("SONRT_")}
            found.append(RunningService(child.pid, argv[-1], settings))
    return found


def child_pid(launcher: int, service: str, cell: str | None = None) -> int | None:
    """The process id of the launcher's child running `service` now (of `cell`, in a fleet), or None."""
    for child in launcher_children(launcher):
        if child.service == service and (cell is None or child.env.get("SONRT_CELL") == cell):
            return child.pid
    return None


@contextmanager
def started_cell(
    workdir: Path,
    services: Sequence[str] = (),
    *,
    cell: str | None = None,
    env: dict[str, str] | None = None,
    echo: TextIO | None = None,
    fresh: bool = True,
    endpoint: str | None = None,
    api_port: int | None = None,
    ready_timeout_s: float = READY_TIMEOUT_S,
    secure: bool = False,
) -> Iterator[StartedCell]:
    """`sonrt up SERVICES` (all by default) with `env` on top of this process's environment.

    `fresh` (tests, campaigns): its files under `workdir` (a job database, calibration, recordings and an
    API token of its own, a rerun starting from nothing) and a cell id and ports nobody else uses; otherwise (the demo)
    the user's files and settings, on `endpoint` and `api_port` if given. The launcher's status lines go
    to `echo` if given; its services' logs always to `workdir/cell.log`. `secure`: `sonrt up --secure` with
    credentials of its own in `workdir/secure`, this process the cell's operator."""
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    child_env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    if fresh:
        # the job database with its write-ahead log: a log left by a killed executive would be replayed
        for leftover in ("jobs.sqlite3", "jobs.sqlite3-wal", "jobs.sqlite3-shm", "calibration.json", "api-token"):
            (workdir / leftover).unlink(missing_ok=True)
        child_env.update(
            SONRT_CELL=cell or f"cell{os.getpid()}x{free_port()}",
            SONRT_API_TOKEN_HOME=str(workdir / "api-token"),
            SONRT_EXECUTIVE_DB=str(workdir / "jobs.sqlite3"),
            SONRT_CALIBRATION=str(workdir / "calibration.json"),
            SONRT_RECORDINGS_DIR=str(workdir / "recordings"),
        )
    elif cell is not None:
        child_env["SONRT_CELL"] = cell
    endpoint = endpoint or (f"tcp/127.0.0.1:{free_port()}" if fresh else ROUTER_ENDPOINT)
    port = api_port or (free_port() if fresh else ClientSettings().api_port)
    child_env["SONRT_API_PORT"] = str(port)
    child_env.update(env or {})
    cell, port = child_env.get("SONRT_CELL") or BusSettings().cell, int(child_env["SONRT_API_PORT"])
    names = tuple(services) or tuple(cell_processes(child_env.get("SONRT_CELL_CONFIG")))
    secure_dir = workdir / "secure" if secure else None
    if secure_dir is not None:
        init(secure_dir, cell, force=True)  # credentials of its own
    argv = ["up", *services, "--listen", endpoint, *(["--secure", "--secure-dir", str(secure_dir)] if secure else [])]
    process, status, log = _launch(argv, child_env, workdir, echo)
    started = StartedCell(
        cell, endpoint, f"http://127.0.0.1:{port}", workdir, child_env, process, log, names, status, secure_dir
    )
    try:
        _wait_ready(started, ready_timeout_s)
        yield started
    finally:
        _stop(process)


def _launch(
    argv: list[str], env: dict[str, str], workdir: Path, echo: TextIO | None
) -> tuple[subprocess.Popen, list[str], Path]:
    """`sonrt <argv>` as a child; its status lines are collected (and echoed), its services' logs go to
    `workdir/cell.log`."""
    log = workdir / "cell.log"
    with open(log, "w") as log_file:
        process = subprocess.Popen(
            [sys.executable, "-m", "sonrt_tools.cli", *argv],
            env=env,
            stdout=subprocess.PIPE,
            stderr=log_file,
            text=True,
            preexec_fn=die_with_parent,
        )
    status: list[str] = []

    def relay() -> None:
        for line in process.stdout:
            status.append(line.rstrip())
            if echo is not None:
                echo.write(line)
                echo.flush()

    threading.Thread(target=relay, daemon=True).start()
    return process, status, log


def _wait_ready(started: StartedCell, timeout_s: float) -> None:
    tokens = {token for name in started.services for token in alive_tokens(name, (started.keys.cell,))}
    _wait_for_tokens(
        started.endpoint,
        started.zenoh_config,
        tokens,
        started.process,
        started.status,
        started.log,
        timeout_s,
        (started.keys.alive_any,),
    )


def _wait_for_tokens(
    endpoint: str,
    config: Path | None,
    tokens: set[str],
    process: subprocess.Popen,
    status: list[str],
    log: Path,
    timeout_s: float,
    watched: tuple[str, ...] = EVERY_TOKEN,
) -> None:
    """Every one of `tokens` on the router; a launcher that exits first is not waited for."""
    deadline = time.monotonic() + timeout_s
    try:
        session = open_session(connect=[endpoint], timeout_s=timeout_s, config_file=config)
    except ConnectionError as exc:
        raise CellNotReady(f"{exc}; the launcher said: {status} (log: {log})") from exc
    present = Liveliness(session, watched)
    try:
        missing = set(tokens)
        while missing:
            if process.poll() is not None or time.monotonic() > deadline:
                shown = ", ".join(sorted(missing)[:12])
                raise CellNotReady(
                    f"{shown} did not come up; the launcher said: " + " | ".join(status) + f" (log: {log})"
                )
            missing = present.wait(missing, timeout_s=1.0)  # wakes to see the launcher
    finally:
        present.close()
        session.close()


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)  # as Ctrl-C: the launcher stops its services itself
        try:
            process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@dataclass
class StartedFleet:
    endpoint: str  # the one router
    api: str  # the fleet API
    fleet: FleetConfig  # with each cell's REST port
    workdir: Path
    env: dict[str, str]
    process: subprocess.Popen
    log: Path
    status: list[str] = field(default_factory=list)
    secure_dir: Path | None = None  # its bus credentials (sonrt_tools.secure), if it runs secure

    @property
    def zenoh_config(self) -> Path | None:
        return client_config(self.secure_dir, OPERATOR) if self.secure_dir is not None else None

    @property
    def token(self) -> str | None:
        """The operator token of every REST API of the fleet (the cells' and the fleet's)."""
        return operator_token(settings_in(self.env))

    def api_client(self, timeout_s: float = 30.0) -> httpx.Client:
        """A client of the fleet API with the operator token (the caller closes it)."""
        return api_client(self.api, timeout_s, token=self.token)

    def cell_api(self, cell: str) -> str:
        return f"http://127.0.0.1:{self.fleet.cell(cell).api_port}"

    def session(self) -> zenoh.Session:
        """A new client session on the fleet's router, as its operator (the caller closes it)."""
        return open_session(connect=[self.endpoint], config_file=self.zenoh_config)

    def service_pid(self, service: str, cell: str | None = None) -> int | None:
        return child_pid(self.process.pid, service, cell)


@contextmanager
def started_fleet(
    workdir: Path,
    cells: Sequence[FleetCell],
    *,
    motion_pool: int = 1,
    env: dict[str, str] | None = None,
    echo: TextIO | None = None,
    ready_timeout_s: float = READY_TIMEOUT_S,
    secure: bool = False,
) -> Iterator[StartedFleet]:
    """`sonrt up --fleet` of `cells` (each given a free REST port unless it has one) on a free router
    port, its files under `workdir`; ready when every cell's services and the fleet API have their
    tokens on the router. `secure`: `--secure` with the fleet's credentials in `workdir/secure`."""
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    fleet = FleetConfig(cells=[c.model_copy(update={"api_port": c.api_port or free_port()}) for c in cells])
    fleet_file = write_fleet(fleet, workdir / "fleet-given.yaml")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    fleet_port = free_port()
    child_env = dict(
        os.environ,
        MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
        SONRT_FLEET_HOME=str(workdir),
        SONRT_FLEET_API_PORT=str(fleet_port),
        SONRT_API_TOKEN_HOME=str(workdir / "api-token"),
        SONRT_RECORDINGS_DIR=str(workdir / "recordings"),
    )
    child_env.update(env or {})
    secure_dir = workdir / "secure" if secure else None
    if secure_dir is not None:
        init(secure_dir, fleet.ids[0], force=True, others=fleet.ids[1:])
    argv = ["up", "--fleet", str(fleet_file), "--motion-pool", str(motion_pool), "--listen", endpoint]
    argv += ["--secure", "--secure-dir", str(secure_dir)] if secure_dir is not None else []
    process, status, log = _launch(argv, child_env, workdir, echo)
    started = StartedFleet(
        endpoint, f"http://127.0.0.1:{fleet_port}", fleet, workdir, child_env, process, log, status, secure_dir
    )
    tokens = set(alive_tokens(FLEET_API, ()))
    for member in fleet.cells:  # each cell's services, with the devices its own config names
        tokens |= {
            token for service in cell_processes(member.cell_config) for token in alive_tokens(service, (member.id,))
        }
    watched = (*(Keys(cell).alive_any for cell in fleet.ids), FLEET_API_TOKEN)  # what the operator may watch
    try:
        _wait_for_tokens(endpoint, started.zenoh_config, tokens, process, status, log, ready_timeout_s, watched)
        yield started
    finally:
        _stop(process)
