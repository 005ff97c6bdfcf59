"""`sonrt up [SERVICE ...]`: an embedded Zenoh router and the services as child processes;
`sonrt up --cells N` (or `--fleet FILE`): a fleet of cells on the one router.

The router is a Python session in router mode on tcp/127.0.0.1:7447. Each child runs
`sonrt run <name>` against it; a service counts as up when its liveliness token appears (a shared
service: its token for every cell it serves). A service that dies is restarted, after a back-off, like
a process manager would (the executive pauses a job while a dependency is gone); one that keeps dying
stops the cell, saying which and why.

A fleet: per cell the arm (sim_arm), perception and the executive (`<service>@<cell>`, each cell with
its cell config, REST port and files under SONRT_FLEET_HOME/<cell>/); once for all cells the sorter,
motion (or a pool of them, `motion#<k>`) and the recorder, and the fleet API (`fleet`).
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from schemas.fleet import FleetConfig
from schemas.settings import ROUTER_ENDPOINT, ClientSettings, FleetSettings, LauncherSettings
from sonrt.bus import Liveliness, open_session
from sonrt.config import cell_keys
from sonrt.fleet import write_fleet
from sonrt.shared import share
from sonrt_tools.runner import CELL_SERVICES, FLEET_API, SHARED_SERVICES, alive_tokens, cell_processes
from sonrt_tools.secure import ROUTER_CONFIG, client_config, ensure, missing_cells
from sonrt_tools.signals import stop_on_signals

READY_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 8.0  # then SIGKILL: everything is down within 10 s
PR_SET_PDEATHSIG = 1
MAX_BACKOFF_S = 8.0
# The simulator is the robot and its world: a fresh sim_arm would be a fresh world (books back in their
# seeded slots, the arm at home), which no restart of a real driver does. Its death stops the cell.
NOT_RESTARTED = frozenset({"sim_arm"})


class RestartPolicy:
    """When a dead service is started again (pure: deaths and clock in, a delay or a refusal out)."""

    def __init__(self, settings: LauncherSettings):
        self.settings = settings
        self.deaths: dict[str, collections.deque] = collections.defaultdict(collections.deque)

    def after_death(self, name: str, now: float) -> tuple[float | None, str]:
        """The wait before `name` is started again, or None to stop the cell; and why, in words."""
        if name.split("@")[0] in NOT_RESTARTED:
            return None, f"{name} is not restarted (a new simulator would be a new world): stopping the cell"
        window, recent = self.settings.restart_window_s, self.deaths[name]
        while recent and now - recent[0] > window:
            recent.popleft()
        if len(recent) >= self.settings.max_restarts:
            return None, f"{name} died {len(recent) + 1} times within {window:.0f} s: stopping the cell"
        delay = min(self.settings.restart_backoff_s * 2 ** len(recent), MAX_BACKOFF_S)
        recent.append(now)
        return (
            delay,
            f"restarting {name} in {delay:.1f} s (restart {len(recent)} of at most {self.settings.max_restarts} within {window:.0f} s)",
        )


def die_with_parent() -> None:
    """Runs in each child before exec: the kernel sends it SIGTERM when the launcher dies, even by SIGKILL,
    so no service outlives its cell (Linux; elsewhere the orderly stop below still applies)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


@dataclass(frozen=True)
class Spec:
    """One child to run: `service` under the display `name`, with `env` on top of the launcher's, up
    when every one of `tokens` (liveliness keys) is on the bus."""

    name: str
    service: str
    tokens: tuple[str, ...]
    env: tuple[tuple[str, str], ...] = ()


def cell_specs(services: list[str], cell: str) -> list[Spec]:
    """One cell, every service of its own: what `sonrt up` runs."""
    return [Spec(name, name, alive_tokens(name, (cell,))) for name in services]


def fleet_specs(fleet: FleetConfig, fleet_file: Path, home: Path, api_port: int, motion_pool: int = 1) -> list[Spec]:
    """A fleet on one router: each cell's own services, the shared ones once (motion as a pool), the fleet API."""
    specs: list[Spec] = []
    shared_env = (("SONRT_FLEET_CONFIG", str(fleet_file)),)
    for service in SHARED_SERVICES:
        size = motion_pool if service == "motion" else 1
        for index in range(size):
            cells = share(fleet.ids, index, size)
            if not cells:
                continue
            name = f"{service}#{index}" if size > 1 else service
            env = (*shared_env, ("SONRT_FLEET_POOL_SIZE", str(size)), ("SONRT_FLEET_POOL_INDEX", str(index)))
            specs.append(Spec(name, service, alive_tokens(service, cells), env))
    for index, cell in enumerate(fleet.cells):
        env = [
            ("SONRT_CELL", cell.id),
            ("SONRT_API_PORT", str(cell.api_port or api_port + index)),
            ("SONRT_EXECUTIVE_DB", str(home / cell.id / "executive.sqlite3")),
            ("SONRT_CALIBRATION", str(home / cell.id / "calibration.json")),
        ]
        if cell.cell_config is not None:
            env.append(("SONRT_CELL_CONFIG", str(cell.cell_config)))
        for service in cell_processes(cell.cell_config, CELL_SERVICES):
            specs.append(Spec(f"{service}@{cell.id}", service, alive_tokens(service, (cell.id,)), tuple(env)))
    specs.append(Spec(FLEET_API, FLEET_API, alive_tokens(FLEET_API, ()), shared_env))
    return specs


@dataclass
class Child:
    spec: Spec
    process: subprocess.Popen
    started: float
    up: bool = False  # its liveliness tokens have been seen since this process started
    restarts: int = 0
    last_lines: collections.deque = field(default_factory=lambda: collections.deque(maxlen=20))

    @property
    def name(self) -> str:
        return self.spec.name

    def why(self) -> str:
        code = self.process.returncode
        reason = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        tail = " | ".join(line for line in self.last_lines if line.strip())[-600:]
        return f"{reason}; last output: {tail}" if tail else reason


class Supervisor:
    """The router and the children, and their orderly end."""

    def __init__(
        self, specs: list[Spec], endpoint: str = ROUTER_ENDPOINT, out=sys.stdout, secure_dir: Path | None = None
    ):
        """`secure_dir`: the cell's credentials and access control (sonrt_tools.secure), which the router
        enforces and each service connects with; None: an open bus (loopback only)."""
        self.specs = specs
        self.endpoint = endpoint
        self.secure_dir = secure_dir
        self.out = out
        self.children: dict[str, Child] = {}
        self.router = None
        self.tokens: Liveliness | None = None
        self.stopping = threading.Event()
        self.policy = RestartPolicy(LauncherSettings())
        self._print_lock = threading.Lock()
        self._width = max([11, *(len(spec.name) for spec in specs)])

    def say(self, line: str) -> None:
        with self._print_lock:
            write_line(self.out, line)

    def tell(self, name: str, what: str) -> None:
        self.say(f"{name:<{self._width}} {what}")

    def start(self) -> None:
        router_config = self.secure_dir / ROUTER_CONFIG if self.secure_dir is not None else None
        self.router = open_session("router", listen=[self.endpoint], config_file=router_config)
        self.tokens = Liveliness(self.router)
        for spec in self.specs:
            self._spawn(spec)

    def _spawn(self, spec: Spec, restarts: int = 0) -> Child:
        process = subprocess.Popen(
            [sys.executable, "-m", "sonrt_tools.cli", "run", spec.service],
            env=self._child_env(spec),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            preexec_fn=die_with_parent,
        )
        child = Child(spec, process, time.monotonic(), restarts=restarts)
        self.children[spec.name] = child
        threading.Thread(target=self._relay, args=(child,), daemon=True).start()
        return child

    def _child_env(self, spec: Spec) -> dict[str, str]:
        env = dict(os.environ, SONRT_ZENOH_CONNECT=self.endpoint, **dict(spec.env))
        if self.secure_dir is not None:
            env["SONRT_ZENOH_CONFIG"] = str(client_config(self.secure_dir, spec.service))  # its own user, nobody else's
        return env

    def _relay(self, child: Child) -> None:
        """Pass a child's log through to stderr, prefixed (stdout keeps one status line per service),
        and keep its last lines to explain a death."""
        for line in child.process.stdout:
            child.last_lines.append(line.rstrip())
            write_line(sys.stderr, f"[{child.name}] {line.rstrip()}")

    def _newly_up(self, pending: set[str], timeout_s: float) -> list[str]:
        """Those of the `pending` children whose tokens are all present (waiting up to `timeout_s` for one)."""
        wanted = {token for name in pending for token in self.children[name].spec.tokens}
        missing = self.tokens.wait(wanted, timeout_s)
        return sorted(name for name in pending if not missing & set(self.children[name].spec.tokens))

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> bool:
        pending = set(self.children)
        deadline = time.monotonic() + timeout_s
        while pending and time.monotonic() < deadline:
            if self.stopping.is_set():
                return False
            for name in sorted(pending):
                child = self.children[name]
                if child.process.poll() is not None:
                    self.tell(name, f"FAILED to start: {child.why()}")
                    return False
            # block on token arrivals; wake every half second to notice a child that died
            for name in self._newly_up(pending, timeout_s=0.5):
                child = self.children[name]
                child.up = True
                self.tell(name, f"up (pid {child.process.pid}, {time.monotonic() - child.started:.1f} s)")
                pending.discard(name)
        for name in sorted(pending):
            self.tell(name, f"FAILED: no liveliness token within {timeout_s:.0f} s")
        return not pending

    def watch(self) -> str | None:
        """Block until a signal asks us to stop (returns None) or a child dies for good (returns its
        name); children that die meanwhile are restarted as the policy allows."""
        while not self.stopping.is_set():
            for name, child in list(self.children.items()):
                if child.process.poll() is None:
                    continue
                self.tell(name, f"DIED: {child.why()}")
                delay, why = self.policy.after_death(name, time.monotonic())
                self.tell(name, why)
                if delay is None:
                    return name
                if self.stopping.wait(delay):
                    return None
                self._spawn(child.spec, child.restarts + 1)
            starting = {name for name, child in self.children.items() if not child.up}
            if not starting:
                self.stopping.wait(0.2)
                continue
            for name in self._newly_up(starting, timeout_s=0.2):
                child = self.children[name]
                child.up = True
                self.tell(
                    name,
                    f"up again (pid {child.process.pid}, restart {child.restarts}, {time.monotonic() - child.started:.1f} s)",
                )
        return None

    def stop(self) -> None:
        self.say("sonrt: stopping")
        for child in self.children.values():
            if child.process.poll() is None:
                child.process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for child in self.children.values():
            try:
                child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.tell(child.name, f"did not stop in {STOP_TIMEOUT_S:.0f} s: killed")
                child.process.kill()
                child.process.wait()
        if self.tokens is not None:
            self.tokens.close()
            self.tokens = None
        if self.router is not None:
            self.router.close()
            self.router = None
        self.say("sonrt: stopped")


def write_line(stream: TextIO, line: str) -> None:
    """A line to `stream`, unless its reader is gone (`sonrt up | head`): the cell goes on, and still stops
    cleanly, when nobody reads it. (A BrokenPipeError in `Supervisor.stop` once skipped the router's close,
    and the launcher hung at exit; one in `_relay` would stop draining a child, which then blocks on its
    full pipe.) The line and its newline go in one write: `print` writes them apart, and with stdout and
    stderr on one pipe (`sonrt up 2>&1 | ...`) a status line landed between a child's log line and its
    newline (the relay writes to stderr from its own thread)."""
    with contextlib.suppress(BrokenPipeError, ValueError):  # the reader is gone; the stream is closed
        stream.write(line + "\n")
        stream.flush()


def is_loopback(endpoint: str) -> bool:
    """tcp/127.0.0.1:7447, tcp/[::1]:7447, tcp/localhost:7447: reachable from this host only."""
    host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
    return host == "localhost" or host.startswith("127.") or host == "::1"


def up(
    services: list[str],
    endpoint: str = ROUTER_ENDPOINT,
    secure_dir: Path | None = None,
    fleet: FleetConfig | None = None,
    motion_pool: int = 1,
) -> int:
    """One cell of `services`, or with `fleet` its cells and the shared services."""
    out = sys.stdout
    if fleet is None:
        cell_id = cell_keys().cell
        specs, what = cell_specs(services, cell_id), f"cell {cell_id}, starting {', '.join(services)}"
    else:
        settings = FleetSettings()
        settings.home.mkdir(parents=True, exist_ok=True)
        fleet_file = write_fleet(fleet, settings.home / "fleet.yaml")
        specs = fleet_specs(fleet, fleet_file, settings.home, ClientSettings().api_port, motion_pool)
        cell_id = fleet.ids[0]
        what = (
            f"a fleet of {len(fleet.ids)} cell(s) ({', '.join(fleet.ids[:10])}{', ...' if len(fleet.ids) > 10 else ''}; {fleet_file}); "
            f"shared: sorter, motion x {motion_pool}, recorder; fleet API on http://{settings.api_host}:{settings.api_port}"
        )
    supervisor = Supervisor(specs, endpoint, out=out, secure_dir=secure_dir)
    if secure_dir is None and not is_loopback(endpoint):
        supervisor.say(f"sonrt up: refusing an open bus on {endpoint}, which other hosts can reach: use --secure")
        return 2
    others = fleet.ids[1:] if fleet is not None else []
    if secure_dir is not None and ensure(secure_dir, cell_id, others):
        supervisor.say(f"sonrt: made the bus credentials and access control in {secure_dir}")
    if secure_dir is not None and (uncovered := missing_cells(secure_dir, [cell_id, *others])):
        supervisor.say(
            f"sonrt up: the access control in {secure_dir} does not cover cell(s) {', '.join(uncovered[:10])}: "
            f"make it anew with `sonrt secure init --dir {secure_dir} --fleet <fleet file> --force`"
        )
        return 2
    stop_on_signals(supervisor.stopping)
    access = (
        f"secure: each service its own credentials, the router's access control from {secure_dir}"
        if secure_dir is not None
        else "OPEN: no credentials, anyone on this host may use the bus (loopback only; --secure for access control)"
    )
    supervisor.say(f"sonrt: router on {endpoint} ({access}), {what}")
    try:
        supervisor.start()
        if not supervisor.wait_ready():
            return 1
        supervisor.say(f"sonrt: all services up; Ctrl-C stops the {'cell' if fleet is None else 'fleet'}")
        died = supervisor.watch()
        return 1 if died else 0
    finally:
        supervisor.stop()
