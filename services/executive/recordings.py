"""A job's recording as the executive's REST API serves it: fetched from the recorder over the bus, in
chunks (no folder shared with it, which may run on another host)."""

from __future__ import annotations

from collections.abc import Iterator

from schemas import endpoints
from schemas.errors import http_status
from schemas.fleet import MAX_CHUNK_BYTES, RecordingChunk, RecordingRequest
from sonrt.bus import RequestFailed


class RecordingMissing(Exception):
    """The recording cannot be served: `kind` says why (schemas/errors.py: not_found, in_progress while it
    is being written, unavailable without a recorder), and `status` is what the REST API answers."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind
        self.status = http_status(kind)


class BusRecordings:
    """A job's recording, fetched from the recorder in chunks (no folder shared with it)."""

    def __init__(self, node):
        self.node = node

    def _chunk(self, job_id: str, offset: int) -> RecordingChunk:
        request = RecordingRequest(job_id=job_id, offset=offset, max_bytes=MAX_CHUNK_BYTES)
        try:
            return self.node.ask(endpoints.recorder_recording, request)
        except RequestFailed as exc:
            if exc.kind == "not_found":
                raise RecordingMissing("not_found", f"job {job_id} has no recording") from exc
            if exc.kind == "in_progress":
                raise RecordingMissing("in_progress", exc.message) from exc
            raise RecordingMissing(
                "unavailable", f"the recorder did not answer ({exc.kind}: {exc.message}): is it running?"
            ) from exc

    def open(self, job_id: str) -> tuple[int, Iterator[bytes]]:
        """(its size, its bytes in chunks); the first chunk is fetched here, so that a missing recording
        is refused before a response starts."""
        first = self._chunk(job_id, 0)

        def chunks() -> Iterator[bytes]:
            chunk = first
            while True:
                yield chunk.data
                offset = chunk.offset + len(chunk.data)
                if offset >= chunk.total_bytes or not chunk.data:
                    return
                chunk = self._chunk(job_id, offset)

        return first.total_bytes, chunks()
