"""The job runner: one job at a time (a sort or a calibration) on its own thread, its record and events
stored and fanned out.

No Zenoh and no HTTP here: the API calls it, and it calls a `Cell` and a `publish` function, so the
whole of it runs in tests with a fake cell.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import ClassVar

from schemas.calibration import CalibrationStatus
from schemas.common import shelf_text
from schemas.config import CellConfig
from schemas.executive import Health, JobEvent, JobRecord, ShelfView
from schemas.settings import Policy
from schemas.target import TargetToken
from services.executive.calibration_job import CalibrationJob
from services.executive.calibration_keeper import CalibrationKeeper
from services.executive.cell import Cell, DependencyLost, ShelfScan, StepFailed
from services.executive.job import Job
from services.executive.sort_job import SortJob

log = logging.getLogger("sonrt.executive")


class Refusal(Exception):
    """What the runner refuses a request with: `kind` is its error kind (schemas/errors.py), which says
    the REST status and the bus error reply; `message` is what the client is told."""

    kind: ClassVar[str]

    @property
    def message(self) -> str:
        return str(self)


class InvalidTarget(Refusal, ValueError):
    """A target the cell can never reach: wrong length, unknown class, or infeasible per the sorter."""

    kind = "invalid_target"


class Busy(Refusal, RuntimeError):
    kind = "busy"

    def __init__(self, job_id: str, help_needed: str | None = None):
        if help_needed:
            super().__init__(
                f"job {job_id} needs help ({help_needed}); resume it (POST /jobs/{job_id}/resume) or cancel it"
            )
        else:
            super().__init__(f"job {job_id} is still active; cancel it or wait until it ends")
        self.job_id = job_id


class NotResumable(Refusal, RuntimeError):
    """A resume of a job that is neither waiting for help nor interrupted."""

    kind = "not_resumable"


class Unavailable(Refusal, RuntimeError):
    """A service needed to accept the request is not reachable."""

    kind = "unavailable"


class NotFound(Refusal, KeyError):
    """No job with this id (its one argument)."""

    kind = "not_found"

    @property
    def message(self) -> str:
        return f"no job {self.args[0]!r}"


class AlreadyFinished(Refusal, RuntimeError):
    kind = "already_finished"

    def __init__(self, record: JobRecord):
        super().__init__(f"job {record.job_id} already ended {record.state}")
        self.record = record


def assumed_shelf(config: CellConfig) -> list[str | None]:
    """The config's book set in the first slots: what the shelf holds, up to order, before any scan."""
    books = [b.cls for b in config.books][: config.shelf.num_slots]
    return books + [None] * (config.shelf.num_slots - len(books))


class JobRunner:
    def __init__(
        self,
        cell: Cell,
        config: CellConfig,
        store,
        dependencies: Sequence[str],
        publish: Callable[[JobEvent], None] | None = None,
        policy: Policy = Policy(),
        new_id: Callable[[], str] = lambda: uuid.uuid4().hex[:12],
        keeper: CalibrationKeeper | None = None,
    ):
        self.cell = cell
        self.keeper = keeper
        self.config = config
        self.store = store
        self.dependencies = tuple(dependencies)
        self.policy = policy
        self._publish = publish
        self._new_id = new_id
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._job: Job | None = None
        self._thread: threading.Thread | None = None
        self._shelf = ShelfView(slots=None)
        interrupted = store.interrupt_unfinished("the executive stopped while this job was active")
        if interrupted:
            log.warning("marked %d job(s) interrupted: %s", len(interrupted), ", ".join(interrupted))
            newest = max((store.get(j) for j in interrupted), key=lambda r: r.created_at)
            if policy.on_restart == "resume" and newest.kind == "sort":
                log.warning("the restart policy is resume: resuming job %s", newest.job_id)
                self.resume(newest.job_id)

    # requests
    def submit(self, target: Sequence[TargetToken] | None) -> JobRecord:
        """Start a sort job."""
        target = list(self.config.default_target if target is None else target)
        problem = self.config.target_rules.problem(target)
        if problem:
            raise InvalidTarget(problem)
        self._check_idle()
        self._check_feasible(target)
        return self._start(lambda job_id: self._sort_job(job_id, target))

    def submit_calibration(self, views: int, dry_run: bool = False) -> JobRecord:
        """Start a calibration job."""
        if self.config.calibration_board is None:
            raise InvalidTarget("the cell config has no calibration_board: there is nothing to calibrate against")
        if self.keeper is None:
            raise Unavailable("this executive has no calibration store")
        self._check_idle()
        return self._start(
            lambda job_id: CalibrationJob(
                job_id,
                self.cell,
                self.config.books,
                views,
                dry_run,
                policy=self.policy,
                listener=self._on_event,
                keeper=self.keeper,
            )
        )

    def _check_idle(self) -> None:
        with self._lock:
            self._raise_if_busy()

    def _raise_if_busy(self) -> None:
        """The caller holds the lock."""
        if self._job is not None and (not self._job.machine.finished or self._job.continuing):
            raise Busy(self._job.record.job_id, self._job.record.help_needed)

    def resume(self, job_id: str) -> JobRecord:
        """Go on with a job a person has helped (needs_help), or run an interrupted job on; either
        starts from a fresh scan of the shelf."""
        with self._lock:
            live = self._job if self._job is not None and self._job.record.job_id == job_id else None
        if isinstance(live, SortJob) and live.machine.phase == "needs_help":  # only a sort asks for help
            live.resume()
            return live.record.model_copy(deep=True)
        record = self.get(job_id)  # raises NotFound
        if record.state != "interrupted":
            raise NotResumable(
                f"job {job_id} is {record.state} ({record.phase}): only a job that needs help or was interrupted resumes"
            )
        if record.kind != "sort":
            raise NotResumable(f"job {job_id} is a {record.kind} job: start a new one instead")
        events = self.store.next_seq(job_id)

        def make(_: str) -> Job:
            job = self._sort_job(job_id, record.target)
            job.continue_run(record, events)
            return job

        return self._start(make)

    def _sort_job(self, job_id: str, target: Sequence[TargetToken]) -> SortJob:
        return SortJob(
            job_id,
            target,
            self.cell,
            self.config.books,
            self.config.shelf,
            policy=self.policy,
            listener=self._on_event,
            on_scan=lambda scan: self._on_scan(job_id, scan),
            keeper=self.keeper,
        )

    def _start(self, make: Callable[[str], Job]) -> JobRecord:
        with self._lock:
            self._raise_if_busy()  # another POST may have won the race since the first check
            job = make(self._new_id())
            self._job = job
            self.store.save(job.record)
            accepted = job.record.model_copy(deep=True)  # before the thread moves it on
            self._thread = threading.Thread(target=job.run, name=f"job-{job.record.job_id}", daemon=True)
            self._thread.start()
            return accepted

    def calibration(self) -> CalibrationStatus:
        if self.keeper is None:
            raise Unavailable("this executive has no calibration store")
        return self.keeper.status()

    def remove_calibration(self) -> CalibrationStatus:
        """Back to cell.yaml's camera mount (not while a job runs: it would change under it)."""
        if self.keeper is None:
            raise Unavailable("this executive has no calibration store")
        with self._lock:  # no job may start while the mount changes
            self._raise_if_busy()
            return self.keeper.remove("removed through the executive's API")

    def _check_feasible(self, target: list[TargetToken]) -> None:
        """Ask the sorter whether the cell's book set can reach the target. Not the last perceived
        shelf: it goes stale (a person puts a fallen book back); the job plans from its own scan."""
        current = assumed_shelf(self.config)
        try:
            plan = self.cell.plan(current, target)
        except (DependencyLost, StepFailed) as exc:
            raise Unavailable(f"cannot check the target with the sorter: {exc}") from exc
        if not plan.feasible:
            raise InvalidTarget(
                f"the sorter finds no way from {shelf_text(current)} to {shelf_text(target)}: {plan.reason}"
            )

    def get(self, job_id: str) -> JobRecord:
        with self._lock:
            if self._job is not None and self._job.record.job_id == job_id:
                return self._job.record.model_copy(deep=True)
        record = self.store.get(job_id)
        if record is None:
            raise NotFound(job_id)
        return record

    def jobs(self, limit: int = 100) -> list[JobRecord]:
        records = self.store.list(limit)
        with self._lock:
            live = self._job.record.model_copy(deep=True) if self._job is not None else None
        return [live if live is not None and r.job_id == live.job_id else r for r in records]

    def cancel(self, job_id: str) -> JobRecord:
        with self._lock:
            job = self._job if self._job is not None and self._job.record.job_id == job_id else None
        if job is None:
            raise AlreadyFinished(self.get(job_id))  # get raises NotFound for an unknown id
        if job.machine.finished:
            raise AlreadyFinished(job.record.model_copy(deep=True))
        job.cancel()
        return job.record.model_copy(deep=True)

    def follow(self, job_id: str, after_seq: int = -1, keepalive_s: float = 15.0) -> Iterator[JobEvent | None]:
        """The job's events from `after_seq` on, as they happen, until it ends; None every
        `keepalive_s` without news (for a keep-alive on the stream)."""
        self.get(job_id)  # raises NotFound
        while True:
            with self._lock:
                live = self._job if self._job is not None and self._job.record.job_id == job_id else None
                if live is None:
                    break
                if after_seq + 1 < live.machine.first_seq:  # an earlier run's events first (a resumed job)
                    earlier = [e for e in self.store.events(job_id, after_seq) if e.seq < live.machine.first_seq]
                else:
                    earlier = []
                # `finished` first: once it is true the terminal event is already in the list
                finished = live.machine.finished
                if not earlier and not finished and not live.machine.events_after(after_seq):
                    self._changed.wait(keepalive_s)
                    finished = live.machine.finished
                fresh = earlier or live.machine.events_after(after_seq)
                finished = finished and not earlier
            if not fresh and not finished:
                yield None
            for event in fresh:
                after_seq = event.seq
                yield event
            if finished:
                return
        yield from self.store.events(job_id, after_seq)  # an earlier job: everything is in the store

    def shelf(self) -> ShelfView:
        with self._lock:
            return self._shelf.model_copy(deep=True)

    def health(self) -> Health:
        missing = self.cell.missing_services()
        alive = {name: name not in missing for name in self.dependencies}
        with self._lock:
            active = self._job.record.job_id if self._job is not None and not self._job.machine.finished else None
        return Health(ok=all(alive.values()), alive=alive, active_job=active)

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the active job's thread to end; True if it has."""
        thread = self._thread
        if thread is None:
            return True
        thread.join(timeout_s)
        return not thread.is_alive()

    def close(self, timeout_s: float = 10.0) -> None:
        """Cancel an active job and wait for it to stop."""
        with self._lock:
            job = self._job
        if job is not None and not job.machine.finished:
            job.cancel("cancelled: the executive is stopping")
        self.wait(timeout_s)

    # from the job thread
    def _on_event(self, event: JobEvent) -> None:
        with self._lock:
            job = self._job
        if job is not None:
            self.store.save(job.record, event)
        else:
            self.store.add_event(event)
        if self._publish is not None:
            try:
                self._publish(event)
            except Exception:  # the bus going away must not stop the job
                log.exception("could not publish event %d of job %s", event.seq, event.job_id)
        with self._changed:
            self._changed.notify_all()

    def _on_scan(self, job_id: str, scan: ShelfScan) -> None:
        problems = list(scan.problems) + [f"{cls} seen outside every slot" for cls in scan.off_shelf]
        view = ShelfView(slots=list(scan.slots), problems=problems, perceived_at=time.time(), job_id=job_id)
        with self._lock:
            self._shelf = view
