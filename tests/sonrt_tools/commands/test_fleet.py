"""`sonrt fleet status`'s table, from the fleet API's cell views (a real fleet prints it in tests/services/fleet)."""

from __future__ import annotations

import io

from rich.console import Console

from schemas.executive import JobRecord, ShelfView
from schemas.fleet import CellList, CellView
from schemas.interface import SERVICE_ROLES
from sonrt_tools.commands.fleet import row, table


def view(
    cell: str, state: str, down: tuple[str, ...] = (), job: JobRecord | None = None, lost_at: float | None = None
) -> CellView:
    return CellView(
        cell=cell,
        state=state,
        alive={role: role not in down for role in SERVICE_ROLES},
        job=job,
        latest_job=job,
        shelf=ShelfView(slots=["R", None, "G"]),
        lost_at=lost_at,
    )


def test_a_lost_cell_says_for_how_long_what_is_down_and_its_paused_job():
    paused = JobRecord(job_id="j7", state="running", phase="paused", created_at=1.0, moves_planned=3, moves_done=1)
    cells = ["b", "lost 4 s", "executive", "j7", "1/3 paused", "R,_,G", ""]
    assert row(view("b", "lost", ("executive",), paused, lost_at=96.0), now=100.0) == cells


def test_the_table_counts_the_lost_cells():
    out = io.StringIO()
    Console(file=out, width=160).print(
        table(CellList(cells=[view("a", "ready"), view("b", "lost", ("arm",), lost_at=1.0)]), now=2.0)
    )
    text = out.getvalue()
    assert "2 cell(s), 1 lost" in text and "arm" in text and "ready" in text
