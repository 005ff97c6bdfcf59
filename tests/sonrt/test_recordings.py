"""Recording paths: a plain job id maps into the recordings directory; anything else is refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from sonrt.recordings import recording_path, recordings_dir


def test_the_directory_defaults_to_recordings_in_the_working_directory(monkeypatch):
    monkeypatch.delenv("SONRT_RECORDINGS_DIR", raising=False)
    assert recordings_dir() == Path("recordings")
    assert recording_path("3f2a9c01d4e5") == Path("recordings/3f2a9c01d4e5.rrd")


def test_the_directory_comes_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SONRT_RECORDINGS_DIR", str(tmp_path))
    assert recording_path("job_1-a") == tmp_path / "job_1-a.rrd"


@pytest.mark.parametrize("job_id", ["", "../etc/passwd", "a/b", "..", ".hidden", "a.rrd", "x" * 65, "é", "a b", "-x"])
def test_ids_that_are_not_plain_names_are_refused(job_id, tmp_path):
    with pytest.raises(ValueError, match="invalid job id"):
        recording_path(job_id, tmp_path)
