"""Zenoh plumbing shared by every service: sessions, typed queryables, requests, publishers, liveliness.

Messages are pydantic models from `schemas/`; they travel as JSON, or as msgpack when the class says
`wire_format = "msgpack"` (camera frames with raw bytes). Every payload that comes in is validated
against its model; a bad one gets an error reply that says what is wrong, and the service keeps serving.
"""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import queue
import threading
import time
from collections.abc import Callable, Collection
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import msgpack
import pydantic
import zenoh

from schemas.common import ErrorReply
from schemas.keys import ANY_CELL, FLEET_API, Keys
from schemas.settings import BusSettings
from sonrt.config import cell_keys

log = logging.getLogger("sonrt.bus")

M = TypeVar("M", bound=pydantic.BaseModel)

JSON = zenoh.Encoding.APPLICATION_JSON
MSGPACK = zenoh.Encoding("application/msgpack")
CLIENT_OPEN_TIMEOUT_S = 15.0
# The most a message may weigh before it is parsed at all (a hostile 100 MB payload is refused unread):
# JSON messages are requests, states and plans (tens of kB); the msgpack ones carry images.
MAX_JSON_BYTES = 4 * 1024 * 1024
MAX_MSGPACK_BYTES = 64 * 1024 * 1024


class ServiceError(Exception):
    """Raised by a handler to answer with an error reply of the given kind."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind
        self.message = message


class RequestFailed(Exception):
    """A request got an error reply, no reply in time, or a reply that does not fit its schema."""

    def __init__(self, kind: str, message: str):
        super().__init__(f"{kind}: {message}")
        self.kind = kind
        self.message = message


def session_config(
    mode: str,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    base: Path | None = None,
    lease_ms: int | None = None,
) -> zenoh.Config:
    """Explicit endpoints, multicast scouting off: tests, local processes and containers behave alike.
    `base`: a Zenoh config file to start from (for what the cell does not set: TLS, authentication).
    `lease_ms`: how soon a silent link (a cable pulled, a container cut off) is dropped, so that the
    liveliness tokens behind it go and the arm's watchdog and the executive's pause act on it."""
    config = zenoh.Config.from_file(str(base)) if base is not None else zenoh.Config()
    if base is not None:
        for key in RELATIVE_PATHS:
            _resolve_next_to(config, Path(base).parent, key)
    config.insert_json5("mode", json.dumps(mode))
    if lease_ms is not None:
        config.insert_json5("transport/link/tx/lease", json.dumps(lease_ms))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


# The file paths a config file may give relative to itself (sonrt.secure writes them so).
RELATIVE_PATHS = (
    "transport/auth/usrpwd/dictionary_file",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
)


def _resolve_next_to(config: zenoh.Config, folder: Path, key: str) -> None:
    """A relative file path in a config file is relative to that file's folder (Zenoh would take it
    relative to the working directory): the folder can then be mounted anywhere."""
    value = json.loads(config.get_json(key))
    if isinstance(value, str) and value and not Path(value).is_absolute():
        config.insert_json5(key, json.dumps(str(folder / value)))


def open_session(
    mode: str = "client",
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    timeout_s: float = CLIENT_OPEN_TIMEOUT_S,
    config_file: Path | None = None,
) -> zenoh.Session:
    """Open a session (endpoints and config file from `BusSettings`, unless given); a client retries
    while its router is still starting."""
    settings = BusSettings()
    if mode == "client" and connect is None:
        connect = settings.zenoh_connect
    base = config_file if config_file is not None else settings.zenoh_config
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(session_config(mode, connect, listen, base, settings.zenoh_lease_ms))
        except zenoh.ZError as exc:
            if mode != "client" or time.monotonic() > deadline:
                raise ConnectionError(f"cannot open a zenoh {mode} session on {connect or listen}: {exc}") from exc
            time.sleep(0.2)  # the router is not up yet: poll until the deadline


def encode(message: pydantic.BaseModel) -> tuple[bytes, zenoh.Encoding]:
    if getattr(message, "wire_format", "json") == "msgpack":
        return msgpack.packb(message.model_dump(mode="python"), use_bin_type=True), MSGPACK
    return message.model_dump_json().encode(), JSON


def decode(payload: bytes, encoding: str, model: type[M]) -> M:
    """Parse and validate; raises ValueError with a readable reason."""
    limit = MAX_MSGPACK_BYTES if getattr(model, "wire_format", "json") == "msgpack" else MAX_JSON_BYTES
    if len(payload) > limit:
        raise ValueError(
            f"payload of {len(payload) / 1e6:.1f} MB, over the {limit / 1e6:.1f} MB a {model.__name__} may have"
        )
    try:
        if encoding.startswith("application/msgpack"):
            data: Any = msgpack.unpackb(payload, raw=False)
        else:
            data = json.loads(payload) if payload else {}
    except RecursionError:  # nesting deeper than the interpreter's stack: no message of the cell is
        raise ValueError(f"payload is not valid {encoding or 'JSON'}: nested too deeply") from None
    except (ValueError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as exc:
        raise ValueError(f"payload is not valid {encoding or 'JSON'}: {exc}") from exc
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        raise ValueError(_describe(exc, model)) from exc


def _describe(exc: pydantic.ValidationError, model: type) -> str:
    problems = "; ".join(
        f"{'.'.join(str(p) for p in err['loc']) or '<root>'}: {err['msg']}" for err in exc.errors(include_url=False)
    )
    return f"invalid {model.__name__}: {problems}"


class Publisher:
    def __init__(self, publisher: zenoh.Publisher):
        self._publisher = publisher

    def put(self, message: pydantic.BaseModel) -> None:
        payload, encoding = encode(message)
        self._publisher.put(payload, encoding=encoding)


class ServiceNode:
    """One service's view of the bus. Handlers run on worker threads, one per queryable, so a slow
    request (a trajectory that takes seconds) never stalls Zenoh's own threads or another key."""

    def __init__(self, name: str, session: zenoh.Session | None = None, cell: str | None = None):
        self.name = name
        self.keys = cell_keys(cell)
        self.cells: tuple[str, ...] = (
            self.keys.cell,
        )  # whose liveliness token it declares (a shared service: several)
        self.queueing = QueueStats()  # how long fleet requests waited for a worker
        self.log = logging.getLogger(f"sonrt.{name}")
        self.session = session or open_session()
        self._declared: list[Any] = []
        self._workers: list[ThreadPoolExecutor] = []
        self._closed = threading.Event()
        self._inbox: queue.Queue[Callable[[], None] | None] | None = None  # the ordered subscriptions' work
        self._inbox_thread: threading.Thread | None = None
        self._inbox_lock = threading.Lock()

    # serving
    def queryable(
        self, key: str, request_model: type[M], handler: Callable[[M], pydantic.BaseModel | None], workers: int = 1
    ) -> None:
        """Serve `key`; requests are handled one at a time in arrival order (`workers` at a time: a handler
        that refuses work while it is busy needs a second worker to answer the refusal at once)."""
        worker = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"{self.name}:{key.rsplit('/', 1)[-1]}")
        self._workers.append(worker)

        def on_query(query: zenoh.Query) -> None:
            if self._closed.is_set():
                query.drop()
                return
            worker.submit(self._answer, query, request_model, handler, None, key)

        self._declared.append(self.session.declare_queryable(key, on_query))

    def fleet_queryable(
        self,
        name: Callable[[Keys], str],
        request_model: type[M],
        handlers: dict[str, Callable[[M], pydantic.BaseModel | None]],
        fleet: Collection[str],
        workers: int = 1,
    ) -> None:
        """Serve the key `name(keys)` of every cell in `handlers` (a shared service), in one declaration with
        the cell a wildcard. Each cell's requests run on workers of its own, so one cell's long request (a
        trajectory of seconds) never holds up another cell's. A cell of the `fleet` that another pool
        member serves is left to it (no reply from here: each cell has one server); a cell outside the
        fleet gets an `unknown_cell` error reply."""
        pools = {
            cell: ThreadPoolExecutor(
                max_workers=workers, thread_name_prefix=f"{self.name}:{cell}:{name(Keys(cell)).rsplit('/', 1)[-1]}"
            )
            for cell in handlers
        }
        self._workers.extend(pools.values())
        listed = ", ".join(list(fleet)[:20])
        fleet = frozenset(fleet)

        def on_query(query: zenoh.Query) -> None:
            if self._closed.is_set():
                query.drop()
                return
            cell = Keys.cell_of(str(query.key_expr))
            if cell in pools:
                arrived = time.monotonic()
                pools[cell].submit(self._answer, query, request_model, handlers[cell], arrived)
            elif cell in fleet:
                query.drop()
            else:
                self.log.warning(
                    "%s: refused a request for cell %r, which this fleet does not have", query.key_expr, cell
                )
                self._reply_error(query, "unknown_cell", f"no cell {cell!r} in this fleet (cells: {listed})")
                query.drop()

        self._declared.append(self.session.declare_queryable(name(Keys(ANY_CELL)), on_query))

    def _answer(
        self,
        query: zenoh.Query,
        request_model: type[M],
        handler: Callable[[M], pydantic.BaseModel | None],
        arrived: float | None = None,
        served: str | None = None,
    ) -> None:
        """`served`: the key this queryable declared; a reply carries it, so that one who asked a
        wildcard (every cell's status) learns which cell answered."""
        key = str(query.key_expr)
        if arrived is not None:
            self.queueing.add(key.split("/", 2)[2], time.monotonic() - arrived)
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                request = decode(payload, str(query.encoding), request_model)
            except ValueError as exc:
                raise ServiceError("invalid_request", str(exc)) from exc
            reply = handler(request)
            if reply is None:  # the handler chose not to answer (a sim's lost frame): the asker sees no reply
                return
            data, encoding = encode(reply)
            query.reply(served if served is not None else query.key_expr, data, encoding=encoding)
        except ServiceError as exc:
            self.log.warning("%s: %s error: %s", key, exc.kind, exc.message)
            self._reply_error(query, exc.kind, exc.message)
        except Exception as exc:  # a bug in a handler must not kill the service
            self.log.exception("%s: handler failed", key)
            self._reply_error(query, "internal", f"{type(exc).__name__}: {exc}")
        finally:
            query.drop()

    @staticmethod
    def _reply_error(query: zenoh.Query, kind: str, message: str) -> None:
        data, encoding = encode(ErrorReply(error=message, kind=kind))
        query.reply_err(data, encoding=encoding)

    def publisher(self, key: str, lossless: bool = False) -> Publisher:
        """`lossless`: block rather than drop when the link is congested (frames a recorder must not lose);
        the default drops, which suits high-rate state where the next sample supersedes the last."""
        congestion = zenoh.CongestionControl.BLOCK if lossless else zenoh.CongestionControl.DROP
        publisher = self.session.declare_publisher(key, congestion_control=congestion)
        self._declared.append(publisher)
        return Publisher(publisher)

    def subscribe(self, key: str, model: type[M], callback: Callable[[M], None], ordered: bool = False) -> None:
        """Call `callback` with every valid message on `key` (an invalid one is logged and dropped).

        `ordered`: Zenoh's thread only queues the raw sample, and one thread of the node decodes and calls
        back, for every ordered subscription in the order the samples arrived (Zenoh keeps each key's order). For a subscriber whose work is slow (the
        recorder decodes 2 MB frames): one that decodes on Zenoh's thread holds up its receive path, and
        a subscriber that falls behind loses samples."""

        def handle(key_expr: str, payload: bytes, encoding: str) -> None:
            try:
                message = decode(payload, encoding, model)
            except ValueError as exc:
                self.log.warning("%s: dropped a sample: %s", key_expr, exc)
                return
            try:
                callback(message)
            except Exception:
                self.log.exception("%s: subscriber callback failed", key_expr)

        def on_sample(sample: zenoh.Sample) -> None:
            args = (str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding))
            if ordered:
                self.post(lambda: handle(*args))
            else:
                handle(*args)

        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def post(self, work: Callable[[], None]) -> None:
        """Run `work` on the node's ordered thread, after everything posted before it."""
        with self._inbox_lock:
            if self._inbox is None:
                self._inbox = queue.Queue()
                self._inbox_thread = threading.Thread(
                    target=self._drain, args=(self._inbox,), name=f"{self.name}:ordered", daemon=True
                )
                self._inbox_thread.start()
        self._inbox.put(work)

    def _drain(self, inbox: queue.Queue[Callable[[], None] | None]) -> None:
        while (work := inbox.get()) is not None:
            try:
                work()
            except Exception:  # one message that cannot be handled must not end the others
                self.log.exception("ordered work failed")

    def declare_alive(self) -> None:
        for cell in self.cells:
            self._declared.append(self.session.liveliness().declare_token(Keys(cell).alive(self.name)))

    # calling
    def request(self, key: str, message: pydantic.BaseModel | None, reply_model: type[M], timeout_s: float = 5.0) -> M:
        return request(self.session, key, message, reply_model, timeout_s)

    def close(self) -> None:
        """Undeclare everything and close the session: a session left open keeps the process alive."""
        if self._closed.is_set():
            return
        self._closed.set()
        for entity in reversed(self._declared):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        for worker in self._workers:
            worker.shutdown(wait=True, cancel_futures=True)
        if self._inbox is not None:  # what was queued before the subscribers went is still handled
            self._inbox.put(None)
            if self._inbox_thread is not None:  # started with the inbox (post)
                self._inbox_thread.join()
        self.session.close()


class QueueStats:
    """Per request key (without its cell): how many came and how long each waited for its worker."""

    def __init__(self, kept: int = 10_000):
        self._lock = threading.Lock()
        self._waits: dict[str, collections.deque[float]] = collections.defaultdict(
            lambda: collections.deque(maxlen=kept)
        )

    def add(self, name: str, waited_s: float) -> None:
        with self._lock:
            self._waits[name].append(waited_s)

    def snapshot(self) -> dict[str, list[float]]:
        with self._lock:
            return {name: list(waits) for name, waits in self._waits.items()}


def request(
    session: zenoh.Session, key: str, message: pydantic.BaseModel | None, reply_model: type[M], timeout_s: float = 5.0
) -> M:
    """One query, the first reply, validated against `reply_model`; raises RequestFailed otherwise."""
    kwargs: dict[str, Any] = {"timeout": timeout_s}
    if message is not None:
        kwargs["payload"], kwargs["encoding"] = encode(message)
    started = time.monotonic()
    for reply in session.get(key, **kwargs):
        if reply.ok is not None:
            sample = reply.ok
            try:
                return decode(sample.payload.to_bytes(), str(sample.encoding), reply_model)
            except ValueError as exc:
                raise RequestFailed("bad_reply", str(exc)) from exc
        try:
            error = decode(reply.err.payload.to_bytes(), str(reply.err.encoding), ErrorReply)
        except ValueError:
            raise RequestFailed("error", reply.err.payload.to_bytes().decode(errors="replace")) from None
        raise RequestFailed(error.kind, error.error)
    waited = time.monotonic() - started
    if waited < 0.9 * timeout_s:  # the router ended the query: no queryable, or it went mid-request
        raise RequestFailed(
            "timeout", f"no reply on {key}: the query ended after {waited:.1f} s with no queryable answering"
        )
    raise RequestFailed("timeout", f"no reply on {key} within {timeout_s} s")


def request_all(
    session: zenoh.Session, keys: dict[str, str], message: pydantic.BaseModel, reply_model: type[M], timeout_s: float
) -> dict[str, M]:
    """One query to each of `keys` (name -> key), all sent before any answer is awaited; each name's
    first valid reply. A name with no reply, an error reply or one that does not fit is left out."""
    payload, encoding = encode(message)
    pending = [
        (name, session.get(key, payload=payload, encoding=encoding, timeout=timeout_s)) for name, key in keys.items()
    ]
    answers: dict[str, M] = {}
    for name, replies in pending:
        for reply in replies:
            if reply.ok is None or name in answers:
                continue
            try:
                answers[name] = decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding), reply_model)
            except ValueError as exc:
                log.warning("%s: a reply that does not fit %s: %s", keys[name], reply_model.__name__, exc)
    return answers


class Liveliness:
    """The services whose liveliness tokens are on the bus now, kept by a subscriber with history (the
    router sends every current token at once, then each change). A plain liveliness get() came back empty
    at times on this Zenoh version although the tokens were there.

    `changed` is notified on every change; give a condition of your own to be woken with your other waits."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        changed: threading.Condition | None = None,
        on_gone: Callable[[str], None] | None = None,
    ):
        self.changed = changed or threading.Condition()
        self._on_gone = on_gone  # called (on Zenoh's thread) with the name of a service whose token went
        self._names: set[str] = set()
        self._subscriber = session.liveliness().declare_subscriber(keys.alive_any, self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).split("/")[-2]
        gone = False
        with self.changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._names.add(name)
            elif name in self._names:
                self._names.discard(name)
                log.warning("%s's liveliness token is gone", name)
                gone = True
            self.changed.notify_all()
        if gone and self._on_gone is not None:
            self._on_gone(name)

    @property
    def names(self) -> set[str]:
        """The services alive now (a copy)."""
        with self.changed:
            return set(self._names)

    def wait_for(self, names: set[str], timeout_s: float, interrupted: Callable[[], bool] = lambda: False) -> set[str]:
        """Block until every one of `names` is alive, `timeout_s` passes or `interrupted()` (checked on every
        notification of `changed`); the names still missing."""
        with self.changed:
            self.changed.wait_for(lambda: names <= self._names or interrupted(), timeout_s)
            return set(names) - self._names

    def close(self) -> None:
        self._subscriber.undeclare()


EVERY_TOKEN = (Keys(ANY_CELL).alive_any, FLEET_API)


class Tokens:
    """The liveliness tokens on the bus under `exprs` (default: every cell's and the fleet API's), kept by
    subscribers with history. A client on a secure cell may watch its own cell's only."""

    def __init__(self, session: zenoh.Session, exprs: tuple[str, ...] = EVERY_TOKEN):
        self._changed = threading.Condition()
        self._present: set[str] = set()
        self._subscribers = [
            session.liveliness().declare_subscriber(expr, self._on_token, history=True) for expr in exprs
        ]

    def _on_token(self, sample: zenoh.Sample) -> None:
        with self._changed:
            (self._present.add if sample.kind == zenoh.SampleKind.PUT else self._present.discard)(str(sample.key_expr))
            self._changed.notify_all()

    def wait(self, tokens: set[str], timeout_s: float) -> set[str]:
        """Block until all of `tokens` are present or `timeout_s` passes; those still missing."""
        with self._changed:
            self._changed.wait_for(lambda: tokens <= self._present, timeout_s)
            return tokens - self._present

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()


def alive_services(session: zenoh.Session, keys: Keys, timeout_s: float = 1.0, settle_s: float = 0.2) -> set[str]:
    """Names of the services whose liveliness tokens are present now: `settle_s` after the last token
    of the router's burst arrived, or at `timeout_s` if none did."""
    deadline = time.monotonic() + timeout_s
    liveliness = Liveliness(session, keys)
    try:
        with liveliness.changed:
            found = liveliness._names
            liveliness.changed.wait_for(lambda: found, timeout=timeout_s)
            while found and time.monotonic() < deadline:  # more tokens of the same burst
                count = len(found)
                if not liveliness.changed.wait_for(
                    lambda: len(found) > count, timeout=min(settle_s, deadline - time.monotonic())
                ):
                    break
            return set(found)
    finally:
        liveliness.close()


def wait_for_services(session: zenoh.Session, keys: Keys, names: set[str], timeout_s: float) -> set[str]:
    """Block until every named service's token is present (no polling); returns the names still missing
    at the timeout."""
    liveliness = Liveliness(session, keys)
    try:
        return liveliness.wait_for(names, timeout_s)
    finally:
        liveliness.close()
