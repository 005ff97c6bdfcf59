"""`sonrt view`: a job's recording summarized from the file, clear errors for unknown or invalid ids."""

from __future__ import annotations

import argparse

import pytest

from services.recorder import rerun_log as paths
from services.recorder.recorder import CellRecorder
from sonrt_tools.commands.view import add_view_command, viewer_command
from tests.services.recorder.conftest import cell, job_events, scanned  # noqa: F401 (fixtures: a real recording to view)


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sonrt")
    add_view_command(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, cell, scanned):  # noqa: F811 (the fixtures imported above)
    directory = tmp_path_factory.mktemp("recordings")
    recorder = CellRecorder(cell, directory)
    events = job_events("viewjob", ["queued", "scanning", "succeeded"])
    recorder.on_event(events[0])
    for frame in scanned.frames:
        recorder.on_camera_frame(frame)
    recorder.on_event(events[1])
    recorder.close()
    return directory


def test_summary_lists_entities_and_frame_counts(recorded, capsys):
    assert run(["view", "viewjob", "--dir", str(recorded), "--summary"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "recording viewjob: 1 blueprint(s)"
    rgb = next(line for line in out if line.split()[0] == f"/{paths.RGB}")
    assert rgb.split()[1:] == ["2", "rows"]
    assert any(line.split() == [f"/{paths.ROBOT}/panda_hand_0", "static"] for line in out)


def test_an_unknown_job_has_no_recording(recorded, capsys):
    assert run(["view", "nosuchjob", "--dir", str(recorded)]) == 1
    assert "no recording of job nosuchjob" in capsys.readouterr().err


def test_an_invalid_id_is_refused(recorded, capsys):
    assert run(["view", "../x", "--dir", str(recorded)]) == 2
    assert "invalid job id" in capsys.readouterr().err


def test_the_viewer_is_the_rerun_command_on_path(recorded, monkeypatch, tmp_path):
    path = recorded / "viewjob.rrd"
    monkeypatch.setenv("PATH", str(tmp_path))  # nothing on PATH: no viewer
    assert viewer_command(path) is None
    viewer = tmp_path / "rerun"
    viewer.write_text("#!/bin/sh\n")
    viewer.chmod(0o755)
    assert viewer_command(path) == [str(viewer), str(path)]
