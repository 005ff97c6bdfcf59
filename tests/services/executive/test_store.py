"""The SQLite job store: records, events, order, and jobs a stopped executive left unfinished."""

from __future__ import annotations

from schemas.executive import JobEvent, JobRecord
from services.executive.store import JobStore


def record(job_id: str, created_at: float, state: str = "succeeded") -> JobRecord:
    phase = "grasping" if state == "running" else state
    return JobRecord(job_id=job_id, state=state, phase=phase, target=["R", None], created_at=created_at)


def event(job_id: str, seq: int) -> JobEvent:
    return JobEvent(
        job_id=job_id,
        seq=seq,
        kind="transition",
        from_phase="queued",
        to_phase="scanning",
        state="running",
        reason=f"step {seq}",
        time=float(seq),
        moves_done=0,
        moves_planned=0,
    )


def test_records_are_updated_in_place_and_listed_newest_first(tmp_path):
    store = JobStore(tmp_path / "db" / "jobs.sqlite3")
    store.save(record("a", 1.0, "queued"))
    store.save(record("b", 2.0))
    store.save(record("a", 1.0, "failed"))
    assert store.get("a").state == "failed"
    assert [r.job_id for r in store.list()] == ["b", "a"]
    assert [r.job_id for r in store.list(limit=1)] == ["b"]
    assert store.get("nope") is None


def test_events_in_order_after_a_given_seq(tmp_path):
    store = JobStore(tmp_path / "jobs.sqlite3")
    for seq in (2, 0, 1):
        store.add_event(event("a", seq))
    store.add_event(event("b", 0))
    assert [e.seq for e in store.events("a")] == [0, 1, 2]
    assert [e.seq for e in store.events("a", after_seq=0)] == [1, 2]


def test_history_is_on_disk_and_unfinished_jobs_are_interrupted_on_reopen(tmp_path):
    path = tmp_path / "jobs.sqlite3"
    first = JobStore(path)
    first.save(record("done", 1.0))
    first.save(record("running", 2.0, "running"))
    first.close()
    second = JobStore(path)
    assert second.interrupt_unfinished("the executive stopped") == ["running"]
    job = second.get("running")
    assert (job.state, job.phase, job.error) == (
        "interrupted",
        "interrupted",
        "the executive stopped",
    ) and job.finished_at
    assert second.interrupt_unfinished("again") == []  # interrupted is where a run ended: not marked twice
    assert second.get("done").state == "succeeded"
