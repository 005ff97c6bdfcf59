"""A service's view of the bus: typed queryables (one cell's, or every cell's of a shared service),
publishers, subscribers (optionally through the node's ordered inbox), its liveliness tokens, and
closing it all down."""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Collection, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Generic

import pydantic
import zenoh

from schemas.common import ErrorReply
from schemas.interface import ANY_CELL, Msg, Query, Rep, Req, Topic
from schemas.keys import Keys
from sonrt.bus.codec import Encoded, M, decode, encode, encoded
from sonrt.bus.requests import ServiceError, request
from sonrt.bus.session import open_session
from sonrt.bus.stats import QueueStats
from sonrt.config import cell_keys


class Publisher(Generic[Msg]):
    def __init__(self, publisher: zenoh.Publisher):
        self._publisher = publisher

    def put(self, message: Msg | Encoded[Msg]) -> None:
        payload, encoding = encoded(message)
        self._publisher.put(payload, encoding=encoding)


class ServiceNode:
    """One service's view of the bus. Handlers run on worker threads, one per queryable, so a slow
    request (a trajectory that takes seconds) never stalls Zenoh's own threads or another key."""

    def __init__(
        self, name: str, session: zenoh.Session | None = None, cell: str | None = None, roles: Sequence[str] = ()
    ):
        """`roles`: those this process fills (its liveliness tokens); by default the one named `name`."""
        self.name = name
        self.roles = tuple(roles) or (name,)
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
    def serve(
        self,
        endpoint: Query[Req, Rep],
        handler: Callable[[Req], Rep | Encoded[Rep] | None],
        workers: int = 1,
        key: str | None = None,
    ) -> None:
        """Serve `endpoint` in this node's cell (or on `key`, one of the endpoint's fleet-wide keys);
        requests are handled one at a time in arrival order (`workers` at a time: a handler that refuses
        work while it is busy needs a second worker to answer the refusal at once)."""
        key = key or self.keys.of(endpoint)
        worker = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"{self.name}:{endpoint.name}")
        self._workers.append(worker)

        def on_query(query: zenoh.Query) -> None:
            if self._closed.is_set():
                query.drop()
                return
            worker.submit(self._answer, query, endpoint.request, handler, None, key)

        self._declared.append(self.session.declare_queryable(key, on_query))

    def serve_shared(
        self,
        endpoint: Query[Req, Rep],
        handlers: dict[str, Callable[[Req], Rep | Encoded[Rep] | None]],
        fleet: Collection[str],
        workers: int = 1,
    ) -> None:
        """Serve `endpoint` for every cell in `handlers` (a shared service), in one declaration with the
        cell a wildcard. Each cell's requests run on workers of its own, so one cell's long request (a
        trajectory of seconds) never holds up another cell's. A cell of the `fleet` that another pool
        member serves is left to it (no reply from here: each cell has one server); a cell outside the
        fleet gets an `unknown_cell` error reply."""
        pools = {
            cell: ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"{self.name}:{cell}:{endpoint.name}")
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
                pools[cell].submit(self._answer, query, endpoint.request, handlers[cell], arrived)
            elif cell in fleet:
                query.drop()
            else:
                self.log.warning(
                    "%s: refused a request for cell %r, which this fleet does not have", query.key_expr, cell
                )
                self._reply_error(query, "unknown_cell", f"no cell {cell!r} in this fleet (cells: {listed})")
                query.drop()

        self._declared.append(self.session.declare_queryable(endpoint.key(ANY_CELL), on_query))

    def _answer(
        self,
        query: zenoh.Query,
        request_model: type[M],
        handler: Callable[[M], pydantic.BaseModel | Encoded | None],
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
            data, encoding = encoded(reply)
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

    def publisher(self, topic: Topic[Msg], keys: Keys | None = None) -> Publisher[Msg]:
        """The topic's publisher in this node's cell (or in `keys`' cell: a shared service's). A lossless topic blocks rather than drops when the
        link is congested (frames a recorder must not lose); the others drop, which suits high-rate state
        where the next sample supersedes the last."""
        congestion = zenoh.CongestionControl.BLOCK if topic.lossless else zenoh.CongestionControl.DROP
        publisher = self.session.declare_publisher((keys or self.keys).of(topic), congestion_control=congestion)
        self._declared.append(publisher)
        return Publisher(publisher)

    def subscribe(
        self, topic: Topic[Msg], callback: Callable[[Msg], None], ordered: bool = False, keys: Keys | None = None
    ) -> None:
        """Call `callback` with every valid message of `topic` in this node's cell (or in `keys`' cell: a
        shared service's); an invalid one is logged and dropped.

        `ordered`: Zenoh's thread only queues the raw sample, and one thread of the node decodes and calls
        back, for every ordered subscription in the order the samples arrived (Zenoh keeps each key's order). For a subscriber whose work is slow (the
        recorder decodes 2 MB frames): one that decodes on Zenoh's thread holds up its receive path, and
        a subscriber that falls behind loses samples."""

        def handle(key_expr: str, payload: bytes, encoding: str) -> None:
            try:
                message = decode(payload, encoding, topic.message)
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

        self._declared.append(self.session.declare_subscriber((keys or self.keys).of(topic), on_sample))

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
        """One token per role this process fills, in each cell it serves."""
        for cell in self.cells:
            for role in self.roles:
                self._declared.append(self.session.liveliness().declare_token(Keys(cell).alive(role)))

    # calling
    def ask(
        self, endpoint: Query[Req, Rep], message: Req, timeout_s: float | None = None, cell: str | None = None
    ) -> Rep:
        """One request to `endpoint` in this node's cell (or `cell`), its reply; RequestFailed otherwise.
        The timeout is the table's unless given (one that depends on the request: a trajectory's length)."""
        key = endpoint.key(cell or self.keys.cell)
        return request(
            self.session, key, message, endpoint.reply, endpoint.timeout_s if timeout_s is None else timeout_s
        )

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
