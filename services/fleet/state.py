"""What the fleet API knows of each cell: its services' liveliness tokens and its executive's latest
status, turned into the view `GET /cells` answers. Pure: the bus side (services.fleet.link) feeds it.

A cell is lost while one of its own roles (the arm, the camera, perception, the executive) has no token. A lost
cell's running job is shown as paused (its executive pauses it while a service is gone, or, if the
executive itself is gone, nothing runs it): never as failed or succeeded, which only the cell may say.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from schemas.executive import TERMINAL_STATES, JobRecord
from schemas.fleet import CellStatus, CellView
from schemas.interface import CELL_ROLES, SERVICE_ROLES

_STATE = {"idle": "ready", "busy": "busy", "needs_help": "needs_help"}


def as_paused(job: JobRecord | None) -> JobRecord | None:
    """A lost cell's job that was running, as the fleet shows it: paused (a job that had ended stays so)."""
    if job is None or job.state in TERMINAL_STATES:
        return job
    return job.model_copy(update={"phase": "paused"})


class FleetState:
    def __init__(self, cells: list[str], clock: Callable[[], float] = time.time):
        self.cells = list(cells)
        self._clock = clock
        self._lock = threading.Lock()
        self._alive: dict[str, set[str]] = {cell: set() for cell in self.cells}
        self._status: dict[str, CellStatus] = {}
        self._seen_at: dict[str, float] = {}
        self._lost_at: dict[str, float] = {cell: clock() for cell in self.cells}  # lost until its services are seen

    def knows(self, cell: str) -> bool:
        return cell in self._alive

    def token(self, cell: str, service: str, present: bool) -> bool:
        """A service's token came or went; True when that changed whether the cell is lost."""
        if cell not in self._alive:
            return False
        with self._lock:
            was_lost = self._lost(cell)
            (self._alive[cell].add if present else self._alive[cell].discard)(service)
            lost = self._lost(cell)
            if lost and not was_lost:
                self._lost_at[cell] = self._clock()
            elif was_lost and not lost:
                self._lost_at.pop(cell, None)
            return lost != was_lost

    def status(self, status: CellStatus) -> None:
        if status.cell not in self._alive:
            return
        with self._lock:
            known = self._status.get(status.cell)
            if known is not None and known.at > status.at:
                return  # an answer overtaken by a newer one
            self._status[status.cell] = status
            self._seen_at[status.cell] = self._clock()

    def _lost(self, cell: str) -> bool:
        return not set(CELL_ROLES) <= self._alive[cell]

    def lost(self, cell: str) -> bool:
        with self._lock:
            return self._lost(cell)

    def view(self, cell: str) -> CellView:
        with self._lock:
            alive = {role: role in self._alive[cell] for role in SERVICE_ROLES}
            status = self._status.get(cell)
            lost = self._lost(cell)
            seen_at, lost_at = self._seen_at.get(cell), self._lost_at.get(cell)
        job = status.active_job if status is not None else None
        if lost:
            state, job = "lost", as_paused(job)
        else:
            state = _STATE[status.state] if status is not None else "ready"
        return CellView(
            cell=cell,
            state=state,
            alive=alive,
            job=job,
            latest_job=status.latest_job if status is not None else None,
            shelf=status.shelf if status is not None else None,
            seen_at=seen_at,
            lost_at=lost_at if lost else None,
        )

    def views(self) -> list[CellView]:
        return [self.view(cell) for cell in self.cells]
