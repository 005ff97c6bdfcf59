"""`sonrt up [SERVICE ...]`: an embedded Zenoh router and the services as child processes.

The router is a Python session in router mode on tcp/127.0.0.1:7447. Each child runs
`sonrt run <name>` against it; a service counts as up when its liveliness token appears. A service
that dies is restarted, after a back-off, like a process manager would (the executive pauses a job
while a dependency is gone); one that keeps dying stops the cell, saying which and why.
"""

from __future__ import annotations

import collections
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from schemas.settings import LauncherSettings
from sonrt.bus import open_session, wait_for_services
from sonrt.config import cell_keys
from sonrt.secure import ROUTER_CONFIG, client_config, ensure

ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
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
        if name in NOT_RESTARTED:
            return None, f"{name} is not restarted (a new simulator would be a new world): stopping the cell"
        window, recent = self.settings.restart_window_s, self.deaths[name]
        while recent and now - recent[0] > window:
            recent.popleft()
        if len(recent) >= self.settings.max_restarts:
            return None, f"{name} died {len(recent) + 1} times within {window:.0f} s: stopping the cell"
        delay = min(self.settings.restart_backoff_s * 2 ** len(recent), MAX_BACKOFF_S)
        recent.append(now)
        return delay, f"restarting {name} in {delay:.1f} s (restart {len(recent)} of at most {self.settings.max_restarts} within {window:.0f} s)"


def die_with_parent() -> None:
    """Runs in each child before exec: the kernel sends it SIGTERM when the launcher dies, even by SIGKILL,
    so no service outlives its cell (Linux; elsewhere the orderly stop below still applies)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


@dataclass
class Child:
    name: str
    process: subprocess.Popen
    started: float
    up: bool = False  # its liveliness token has been seen since this process started
    restarts: int = 0
    last_lines: collections.deque = field(default_factory=lambda: collections.deque(maxlen=20))

    def why(self) -> str:
        code = self.process.returncode
        reason = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        tail = " | ".join(line for line in self.last_lines if line.strip())[-600:]
        return f"{reason}; last output: {tail}" if tail else reason


class Cell:
    """The router and the children, and their orderly end."""

    def __init__(self, services: list[str], endpoint: str = ROUTER_ENDPOINT, out=sys.stdout, secure_dir: Path | None = None):
        """`secure_dir`: the cell's credentials and access control (sonrt.secure), which the router
        enforces and each service connects with; None: an open bus (loopback only)."""
        self.services = services
        self.endpoint = endpoint
        self.secure_dir = secure_dir
        self.out = out
        self.keys = cell_keys()
        self.children: dict[str, Child] = {}
        self.router = None
        self.stopping = threading.Event()
        self.policy = RestartPolicy(LauncherSettings())
        self._print_lock = threading.Lock()

    def say(self, line: str) -> None:
        with self._print_lock:
            print(line, file=self.out, flush=True)

    def start(self) -> None:
        router_config = self.secure_dir / ROUTER_CONFIG if self.secure_dir is not None else None
        self.router = open_session("router", listen=[self.endpoint], config_file=router_config)
        for name in self.services:
            self._spawn(name)

    def _spawn(self, name: str, restarts: int = 0) -> Child:
        process = subprocess.Popen(
            [sys.executable, "-m", "sonrt.cli", "run", name],
            env=self._child_env(name),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            preexec_fn=die_with_parent,
        )
        child = Child(name, process, time.monotonic(), restarts=restarts)
        self.children[name] = child
        threading.Thread(target=self._relay, args=(child,), daemon=True).start()
        return child

    def _child_env(self, name: str) -> dict[str, str]:
        env = dict(os.environ, SONRT_ZENOH_CONNECT=self.endpoint)
        if self.secure_dir is not None:
            env["SONRT_ZENOH_CONFIG"] = str(client_config(self.secure_dir, name))  # its own user, nobody else's
        return env

    def _relay(self, child: Child) -> None:
        """Pass a child's log through to stderr, prefixed (stdout keeps one status line per service),
        and keep its last lines to explain a death."""
        for line in child.process.stdout:
            child.last_lines.append(line.rstrip())
            print(f"[{child.name}] {line.rstrip()}", file=sys.stderr, flush=True)

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> bool:
        pending = set(self.children)
        deadline = time.monotonic() + timeout_s
        while pending and time.monotonic() < deadline:
            if self.stopping.is_set():
                return False
            for name in sorted(pending):
                child = self.children[name]
                if child.process.poll() is not None:
                    self.say(f"{name:<11} FAILED to start: {child.why()}")
                    return False
            # block on token arrivals; wake every half second to notice a child that died
            missing = wait_for_services(self.router, self.keys, pending, timeout_s=0.5)
            for name in sorted(pending - missing):
                child = self.children[name]
                child.up = True
                self.say(f"{name:<11} up (pid {child.process.pid}, {time.monotonic() - child.started:.1f} s)")
            pending = missing
        for name in sorted(pending):
            self.say(f"{name:<11} FAILED: no liveliness token within {timeout_s:.0f} s")
        return not pending

    def watch(self) -> str | None:
        """Block until a signal asks us to stop (returns None) or a child dies for good (returns its
        name); children that die meanwhile are restarted as the policy allows."""
        while not self.stopping.is_set():
            for name, child in list(self.children.items()):
                if child.process.poll() is None:
                    continue
                self.say(f"{name:<11} DIED: {child.why()}")
                delay, why = self.policy.after_death(name, time.monotonic())
                self.say(f"{name:<11} {why}")
                if delay is None:
                    return name
                if self.stopping.wait(delay):
                    return None
                self._spawn(name, child.restarts + 1)
            starting = {name for name, child in self.children.items() if not child.up}
            if not starting:
                self.stopping.wait(0.2)
                continue
            for name in sorted(starting - wait_for_services(self.router, self.keys, starting, timeout_s=0.2)):
                child = self.children[name]
                child.up = True
                self.say(f"{name:<11} up again (pid {child.process.pid}, restart {child.restarts}, {time.monotonic() - child.started:.1f} s)")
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
                self.say(f"{child.name:<11} did not stop in {STOP_TIMEOUT_S:.0f} s: killed")
                child.process.kill()
                child.process.wait()
        if self.router is not None:
            self.router.close()
            self.router = None
        self.say("sonrt: stopped")


def is_loopback(endpoint: str) -> bool:
    """tcp/127.0.0.1:7447, tcp/[::1]:7447, tcp/localhost:7447: reachable from this host only."""
    host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
    return host == "localhost" or host.startswith("127.") or host == "::1"


def up(services: list[str], endpoint: str = ROUTER_ENDPOINT, secure_dir: Path | None = None) -> int:
    cell = Cell(services, endpoint, secure_dir=secure_dir)
    if secure_dir is None and not is_loopback(endpoint):
        cell.say(f"sonrt up: refusing an open bus on {endpoint}, which other hosts can reach: use --secure")
        return 2
    if secure_dir is not None and ensure(secure_dir, cell.keys.cell):
        cell.say(f"sonrt: made the cell's bus credentials and access control in {secure_dir}")
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: cell.stopping.set())
    access = (
        f"secure: each service its own credentials, the router's access control from {secure_dir}" if secure_dir is not None
        else "OPEN: no credentials, anyone on this host may use the bus (loopback only; --secure for access control)"
    )
    cell.say(f"sonrt: router on {endpoint} ({access}), cell {cell.keys.cell}, starting {', '.join(services)}")
    try:
        cell.start()
        if not cell.wait_ready():
            return 1
        cell.say("sonrt: all services up; Ctrl-C stops the cell")
        died = cell.watch()
        return 1 if died else 0
    finally:
        cell.stop()
