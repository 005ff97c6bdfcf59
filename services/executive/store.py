"""Job history in SQLite (stdlib sqlite3), so a restart of the executive keeps it.

The database is `SONRT_EXECUTIVE_DB`, by default `~/.sonrt/executive.sqlite3` (outside the repo, so a
checkout, a container volume or a test's tmp dir can each hold their own). Records and events are
stored as their JSON; the few columns beside them are for ordering and lookup. It keeps a write-ahead log
beside itself (`<db>-wal`, `<db>-shm`: a copy of the database while the executive runs needs all three).
"""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

from schemas.executive import TERMINAL_STATES, JobEvent, JobRecord
from schemas.settings import ExecutiveSettings

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    job_id TEXT PRIMARY KEY,
    created_at REAL NOT NULL,
    state TEXT NOT NULL,
    record TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS events (
    job_id TEXT NOT NULL,
    seq INTEGER NOT NULL,
    event TEXT NOT NULL,
    PRIMARY KEY (job_id, seq)
);
"""


class JobStore:
    """Thread-safe: the job thread writes while API threads read."""

    def __init__(self, path: str | Path | None = None):
        self.path = Path(path) if path else ExecutiveSettings().job_db
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False)
        # A write-ahead log, still synced at every commit (synchronous FULL): 0.35 ms a commit here against
        # 1.3 ms with the default rollback journal, and every event as durable as before.
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        with self._lock, self._db:
            self._db.executescript(_SCHEMA)

    def save(self, record: JobRecord, event: JobEvent | None = None) -> None:
        """The job's record, and the event that changed it if given, in one transaction."""
        with self._lock, self._db:
            self._db.execute(
                "INSERT INTO jobs (job_id, created_at, state, record) VALUES (?, ?, ?, ?) "
                "ON CONFLICT(job_id) DO UPDATE SET state = excluded.state, record = excluded.record",
                (record.job_id, record.created_at, record.state, record.model_dump_json()),
            )
            if event is not None:
                self._add_event(event)

    def add_event(self, event: JobEvent) -> None:
        with self._lock, self._db:
            self._add_event(event)

    def _add_event(self, event: JobEvent) -> None:
        self._db.execute(
            "INSERT OR REPLACE INTO events (job_id, seq, event) VALUES (?, ?, ?)",
            (event.job_id, event.seq, event.model_dump_json()),
        )

    def get(self, job_id: str) -> JobRecord | None:
        with self._lock:
            row = self._db.execute("SELECT record FROM jobs WHERE job_id = ?", (job_id,)).fetchone()
        return JobRecord.model_validate_json(row[0]) if row else None

    def list(self, limit: int = 100) -> list[JobRecord]:
        """Newest first."""
        with self._lock:
            rows = self._db.execute("SELECT record FROM jobs ORDER BY created_at DESC LIMIT ?", (limit,)).fetchall()
        return [JobRecord.model_validate_json(r[0]) for r in rows]

    def events(self, job_id: str, after_seq: int = -1) -> list[JobEvent]:
        with self._lock:
            rows = self._db.execute(
                "SELECT event FROM events WHERE job_id = ? AND seq > ? ORDER BY seq", (job_id, after_seq)
            ).fetchall()
        return [JobEvent.model_validate_json(r[0]) for r in rows]

    def interrupt_unfinished(self, reason: str) -> list[str]:
        """Mark jobs a previous executive left active as interrupted, the shelf as their last scan saw it
        (it cannot know what the arm did since); a resume runs them on from a fresh scan."""
        with self._lock:
            rows = self._db.execute(
                f"SELECT record FROM jobs WHERE state NOT IN ({','.join('?' * len(TERMINAL_STATES))})",
                tuple(TERMINAL_STATES),
            ).fetchall()
        interrupted = []
        for (text,) in rows:
            record = JobRecord.model_validate_json(text)
            record.state = record.phase = "interrupted"
            record.error = reason
            record.finished_at = time.time()
            self.save(record)
            interrupted.append(record.job_id)
        return interrupted

    def next_seq(self, job_id: str) -> int:
        """The seq the job's next event gets."""
        with self._lock:
            row = self._db.execute("SELECT MAX(seq) FROM events WHERE job_id = ?", (job_id,)).fetchone()
        return 0 if row[0] is None else row[0] + 1

    def close(self) -> None:
        with self._lock:
            self._db.close()
