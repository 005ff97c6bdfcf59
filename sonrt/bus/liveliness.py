"""Who is on the bus: the liveliness tokens present now, kept by one tracker for every use (the
executive's dependencies and the arm's watchdog, by service name within a cell; the launcher and the
harness, by token key across cells and the fleet API)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import zenoh

from schemas.keys import ANY_CELL, FLEET_API_TOKEN, Keys

log = logging.getLogger("sonrt.bus")

EVERY_TOKEN = (Keys(ANY_CELL).alive_any, FLEET_API_TOKEN)


def service_of(token: str) -> str:
    """The service a liveliness token (`sonrt/<cell>/<service>/alive`) stands for."""
    return token.split("/")[-2]


class Liveliness:
    """The liveliness tokens on the bus under `exprs` (default: every cell's and the fleet API's), kept by
    subscribers with history (the router sends every current token at once, then each change). A plain
    liveliness get() came back empty at times on this Zenoh version although the tokens were there. A
    client on a secure cell may watch its own cell's only (`of_cell`).

    `changed` is notified on every change; give a condition of your own to be woken with your other waits.
    `on_gone` is called (on Zenoh's thread) with the service name of a token that went; `warn_gone` logs it."""

    def __init__(
        self,
        session: zenoh.Session,
        exprs: tuple[str, ...] = EVERY_TOKEN,
        changed: threading.Condition | None = None,
        on_gone: Callable[[str], None] | None = None,
        warn_gone: bool = False,
    ):
        self.changed = changed or threading.Condition()
        self._on_gone = on_gone
        self._warn_gone = warn_gone
        self._present: set[str] = set()
        self._subscribers = [
            session.liveliness().declare_subscriber(expr, self._on_token, history=True) for expr in exprs
        ]

    @classmethod
    def of_cell(
        cls,
        session: zenoh.Session,
        keys: Keys,
        changed: threading.Condition | None = None,
        on_gone: Callable[[str], None] | None = None,
    ) -> Liveliness:
        """The services of one cell (by name: `names`, `wait_for`); a token that goes is logged."""
        return cls(session, (keys.alive_any,), changed, on_gone, warn_gone=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        token = str(sample.key_expr)
        gone = False
        with self.changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._present.add(token)
            elif token in self._present:
                self._present.discard(token)
                if self._warn_gone:
                    log.warning("%s's liveliness token is gone", service_of(token))
                gone = True
            self.changed.notify_all()
        if gone and self._on_gone is not None:
            self._on_gone(service_of(token))

    @property
    def names(self) -> set[str]:
        """The services alive now (a copy)."""
        with self.changed:
            return self._names()

    def _names(self) -> set[str]:
        """The caller holds `changed`."""
        return {service_of(token) for token in self._present}

    def wait(self, tokens: set[str], timeout_s: float) -> set[str]:
        """Block until all of `tokens` (keys) are present or `timeout_s` passes; those still missing."""
        with self.changed:
            self.changed.wait_for(lambda: tokens <= self._present, timeout_s)
            return tokens - self._present

    def wait_for(self, names: set[str], timeout_s: float, interrupted: Callable[[], bool] = lambda: False) -> set[str]:
        """Block until every one of `names` (services) is alive, `timeout_s` passes or `interrupted()`
        (checked on every notification of `changed`); the names still missing."""
        with self.changed:
            self.changed.wait_for(lambda: names <= self._names() or interrupted(), timeout_s)
            return set(names) - self._names()

    def settled_names(self, timeout_s: float, deadline: float, settle_s: float) -> set[str]:
        """The services alive once the router's burst of tokens is in: `settle_s` after the last token
        arrived (at most until `deadline`, a monotonic time), or at `timeout_s` if none did."""
        with self.changed:
            found = self._present
            self.changed.wait_for(lambda: found, timeout=timeout_s)
            while found and time.monotonic() < deadline:  # more tokens of the same burst
                count = len(found)
                if not self.changed.wait_for(
                    lambda: len(found) > count, timeout=min(settle_s, deadline - time.monotonic())
                ):
                    break
            return self._names()

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()


def alive_services(session: zenoh.Session, keys: Keys, timeout_s: float = 1.0, settle_s: float = 0.2) -> set[str]:
    """Names of the services whose liveliness tokens are present now: `settle_s` after the last token
    of the router's burst arrived, or at `timeout_s` if none did."""
    deadline = time.monotonic() + timeout_s
    liveliness = Liveliness.of_cell(session, keys)
    try:
        return liveliness.settled_names(timeout_s, deadline, settle_s)
    finally:
        liveliness.close()


def wait_for_services(session: zenoh.Session, keys: Keys, names: set[str], timeout_s: float) -> set[str]:
    """Block until every named service's token is present (no polling); returns the names still missing
    at the timeout."""
    liveliness = Liveliness.of_cell(session, keys)
    try:
        return liveliness.wait_for(names, timeout_s)
    finally:
        liveliness.close()
