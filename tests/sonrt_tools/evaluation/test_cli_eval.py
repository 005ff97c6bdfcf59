"""`sonrt eval` as a user runs it: a short real campaign (one clean, one disturbed, one slipping trial)
against a cell it starts itself, and its files agree with the trials' records; a campaign on a moved camera
against a running cell (the whole cell the end-to-end tests share, tests/cell.py, reset first)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sonrt_tools.evaluation.campaign import summarize
from sonrt_tools.evaluation.cli_eval import configure, main
from sonrt_tools.evaluation.report import load_results, report_markdown

CAMPAIGN_TIMEOUT_S = 420


def test_bad_arguments_are_refused_before_any_cell_is_touched(capsys, tmp_path):
    assert main(["--trials", "4", "--disturb-rate", "0.7", "--slip-rate", "0.7", "--out", str(tmp_path)]) == 2
    assert "one fault at most" in capsys.readouterr().err
    import argparse

    parser = configure(argparse.ArgumentParser())
    with pytest.raises(SystemExit):
        parser.parse_args(["--trials", "2", "--slip-rate", "2"])
    with pytest.raises(SystemExit):
        parser.parse_args(["--trials", "2", "--camera-offset", "1,2"])
    assert not any(tmp_path.iterdir())


@pytest.mark.e2e
def test_a_short_campaign_with_each_fault_writes_a_report_that_agrees_with_its_trials(tmp_path: Path):
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "sonrt_tools.evaluation.cli_eval",
            "--trials",
            "3",
            "--seed",
            "1",
            "--disturb-rate",
            "0.34",
            "--slip-rate",
            "0.34",
            "--start-cell",
            "--out",
            str(tmp_path),
            "--run",
            "short",
        ],
        capture_output=True,
        text=True,
        timeout=CAMPAIGN_TIMEOUT_S,
    )
    folder = tmp_path / "short"
    results = load_results(folder)
    assert results.complete, run.stdout + run.stderr
    trials = results.trials
    assert sorted(t.spec.fault for t in trials) == ["disturb", "none", "slip"]
    assert all(t.fault_applied for t in trials if t.spec.fault != "none"), [t.fault_detail for t in trials]

    # the summary and the report are exactly what the records give
    assert results.summary == summarize(trials)
    assert (folder / "report.md").read_text() == report_markdown(results)
    s = results.summary
    assert s.trials == 3 and s.overall.successes == sum(t.outcome == "success" for t in trials)
    assert f"| all | {s.overall.successes}/3 = " in (folder / "report.md").read_text()
    assert run.returncode == (0 if s.overall.successes == 3 else 1)

    for t in trials:
        assert t.error is None, t.error
        assert t.job_state in ("succeeded", "failed")
        assert t.initial_truth is not None and t.final_truth is not None and t.lower_bound is not None
        assert (t.outcome == "success") == (t.job_state == "succeeded" and t.final_truth == t.target)
        assert len(t.move_motion_s) == t.moves_done and all(m > 0 for m in t.move_motion_s)
        assert t.recording and Path(t.recording).is_file()
    clean = next(t for t in trials if t.spec.fault == "none")
    assert clean.outcome == "success" and clean.first_plan_moves == clean.lower_bound == clean.moves_done
    assert s.silent_failures == 0  # whatever a fault does, the job must not claim a shelf it does not have
    for failure in s.failures:
        assert failure.reason and failure.job_id in {t.job_id for t in trials}
        assert failure.reason in (folder / "report.md").read_text()


@pytest.mark.e2e
def test_a_campaign_on_a_moved_camera_that_forgets_its_calibration_recalibrates_in_every_trial(
    tmp_path: Path, whole_cell
):
    whole_cell.reset_cell()
    started = whole_cell.started
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "sonrt_tools.evaluation.cli_eval",
            "--trials",
            "2",
            "--seed",
            "3",
            "--camera-offset",
            "0.02,0,0",
            "--forget-calibration",
            "--api",
            started.api,
            "--zenoh",
            started.endpoint,
            "--out",
            str(tmp_path),
            "--run",
            "moved",
        ],
        capture_output=True,
        text=True,
        timeout=CAMPAIGN_TIMEOUT_S,
        env=started.env,  # as on the cell's host: its cell id and operator token are found there
    )
    results = load_results(tmp_path / "moved")
    assert results.complete and run.returncode == 0, run.stdout + run.stderr
    assert results.settings.forget_calibration and results.settings.camera_offset_xyz == (0.02, 0.0, 0.0)
    assert results.settings.api == started.api and not results.settings.started_cell
    for t in results.trials:
        assert t.outcome == "success" and t.recalibrations == 1 and t.drift_alarms == 1, (t.job_error, t.timeline)
        assert t.max_mount_shift_mm > 8.0 and t.calibration_error_mm < 1.0 and t.calibration_error_deg < 0.1
    report = (tmp_path / "moved" / "report.md").read_text()
    assert "## Camera mount" in report and "recalibrations per trial: median 1.00" in report
    assert "the calibration removed before every trial" in report
