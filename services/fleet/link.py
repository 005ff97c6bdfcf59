"""The fleet API's side of the bus: every cell's liveliness tokens and job events (one subscriber each,
the cell a wildcard), each executive's status (a query to each, twice a second), and the requests the
API passes on to one cell's executive (services.executive.bus_api)."""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import zenoh

from schemas import endpoints
from schemas.errors import http_status
from schemas.executive import JobAccepted, JobEvent, JobRecord, SortRequest
from schemas.fleet import CellJob, CellView, FleetEvent, JobRef, JobsQuery, StatusQuery
from schemas.interface import Query, Rep, Req
from schemas.keys import ANY_CELL, Keys
from services.fleet.state import FleetState
from sonrt.bus import RequestFailed, decode, request_all

log = logging.getLogger("sonrt.fleet")

POLL_PERIOD_S = 0.5
SUBSCRIBER_BACKLOG = 1000  # events a slow SSE client may fall behind by before it is dropped


class CellRefused(Exception):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


class EventHub:
    """Fan-out of the fleet's events to every SSE client, each with a queue of its own; a client that
    falls SUBSCRIBER_BACKLOG behind is dropped (its stream ends) rather than holding the others up."""

    def __init__(self):
        self._lock = threading.Lock()
        self._queues: list[queue.Queue] = []

    def publish(self, event: FleetEvent) -> None:
        with self._lock:
            for q in list(self._queues):
                try:
                    q.put_nowait(event)
                except queue.Full:
                    self._queues.remove(q)
                    q.queue.clear()
                    q.put_nowait(None)  # tells the stream it was dropped

    def follow(self, keepalive_s: float) -> Iterator[FleetEvent | None]:
        """Events from now on (the client is registered before this returns); None every `keepalive_s`
        without one. Ends when the client is dropped."""
        q: queue.Queue = queue.Queue(SUBSCRIBER_BACKLOG)
        with self._lock:
            self._queues.append(q)

        def events() -> Iterator[FleetEvent | None]:
            try:
                while True:
                    try:
                        event = q.get(timeout=keepalive_s)
                    except queue.Empty:
                        yield None
                        continue
                    if event is None:
                        log.warning("an event stream fell %d events behind: dropped", SUBSCRIBER_BACKLOG)
                        return
                    yield event
            finally:
                with self._lock:
                    if q in self._queues:
                        self._queues.remove(q)

        return events()


class FleetLink:
    def __init__(self, node, state: FleetState, hub: EventHub):
        """The subscribers are raw (not ServiceNode's): their callbacks need each sample's key, the cell in it."""
        self.node = node
        self.session: zenoh.Session = node.session
        self.state = state
        self.hub = hub
        self.any = Keys(ANY_CELL)
        self._stop = threading.Event()
        self._fanout = ThreadPoolExecutor(max_workers=8, thread_name_prefix="fleet:ask")
        self._tokens = self.session.liveliness().declare_subscriber(self.any.alive_any, self._on_token, history=True)
        self._events = self.session.declare_subscriber(self.any.executive_events, self._on_event)
        self._poller = threading.Thread(target=self._poll, name="fleet:poll", daemon=True)
        self._poller.start()

    def close(self) -> None:
        self._stop.set()
        self._poller.join(2 * POLL_PERIOD_S + endpoints.executive_status.timeout_s)
        for entity in (self._events, self._tokens):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        self._fanout.shutdown(wait=False, cancel_futures=True)

    # what the bus tells us
    def _on_token(self, sample: zenoh.Sample) -> None:
        _, cell, service, _ = str(sample.key_expr).split("/", 3)
        if self.state.token(cell, service, sample.kind == zenoh.SampleKind.PUT):
            log.warning("cell %s is %s", cell, "lost" if self.state.lost(cell) else "back")

    def _on_event(self, sample: zenoh.Sample) -> None:
        cell = Keys.cell_of(str(sample.key_expr))
        if not self.state.knows(cell):
            return
        try:
            event = decode(sample.payload.to_bytes(), str(sample.encoding), JobEvent)
        except ValueError as exc:
            log.warning("%s: dropped an event: %s", sample.key_expr, exc)
            return
        self.hub.publish(FleetEvent(cell=cell, event=event))
        self._fanout.submit(self.refresh_cell, cell)  # the view follows the job at once, not at the next poll

    def refresh_cell(self, cell: str) -> None:
        try:
            self.state.status(self.node.ask(endpoints.executive_status, StatusQuery(), cell=cell))
        except RequestFailed as exc:
            log.info("cell %s: no status (%s)", cell, exc)

    def _poll(self) -> None:
        while not self._stop.wait(POLL_PERIOD_S):
            self.refresh()

    def ask_every_cell(self, endpoint: Query[Req, Rep], message: Req) -> dict[str, Rep]:
        """Each cell's answer, one query per cell (sent at once). Not one wildcard query: a secure
        router hands a service only the queries of the keys it serves (sonrt/<cell>/executive/...)."""
        keys = {cell: endpoint.key(cell) for cell in self.state.cells}
        try:
            return request_all(self.session, keys, message, endpoint.reply, endpoint.timeout_s)
        except zenoh.ZError as exc:  # the session closing under us
            if not self._stop.is_set():
                log.warning("a query to every cell failed: %s", exc)
            return {}

    def refresh(self) -> None:
        """Every executive's status."""
        for status in self.ask_every_cell(endpoints.executive_status, StatusQuery()).values():
            self.state.status(status)

    # what the API asks
    def cells(self) -> list[CellView]:
        return self.state.views()

    def _ask(self, cell: str, endpoint: Query[Req, Rep], message: Req) -> Rep:
        if not self.state.knows(cell):
            raise CellRefused(404, f"no cell {cell!r} in this fleet (cells: {', '.join(self.state.cells[:20])})")
        if self.state.lost(cell):
            missing = [name for name, up in self.state.view(cell).alive.items() if not up]
            raise CellRefused(503, f"cell {cell} is lost ({', '.join(missing)} not alive)")
        try:
            return self.node.ask(endpoint, message, cell=cell)
        except RequestFailed as exc:
            # the status the cell's own REST API answers its refusal with (schemas/errors.py; 502, logged,
            # for a kind that table lacks)
            raise CellRefused(http_status(exc.kind), f"cell {cell}: {exc.message}") from exc

    def sort(self, cell: str, request: SortRequest) -> JobAccepted:
        accepted = self._ask(cell, endpoints.executive_sort, request)
        log.info("cell %s: sort job %s accepted", cell, accepted.job_id)
        return accepted

    def sort_many(self, requests: dict[str, SortRequest]) -> dict[str, JobAccepted | CellRefused]:
        """Every cell's sort at once (each waits for its sorter's feasibility check)."""

        def one(cell: str, request: SortRequest):
            try:
                return self.sort(cell, request)
            except CellRefused as exc:
                return exc

        futures = {cell: self._fanout.submit(one, cell, request) for cell, request in requests.items()}
        return {cell: future.result() for cell, future in futures.items()}

    def cancel(self, cell: str, job_id: str) -> JobRecord:
        return self._ask(cell, endpoints.executive_cancel, JobRef(job_id=job_id))

    def jobs(self, limit: int) -> tuple[list[CellJob], list[str]]:
        """Every cell's newest `limit` jobs, merged newest first; and the cells that did not answer."""
        answers = self.ask_every_cell(endpoints.executive_jobs, JobsQuery(limit=limit))
        found = [CellJob(cell=cell, job=job) for cell, listed in answers.items() for job in listed.jobs]
        found.sort(key=lambda c: c.job.created_at, reverse=True)
        return found[:limit], [cell for cell in self.state.cells if cell not in answers]
