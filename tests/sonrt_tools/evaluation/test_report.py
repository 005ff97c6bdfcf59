"""The campaign's files: results.json round-trips, report.md states the figures, the plots are real PNGs."""

from __future__ import annotations

import matplotlib.image

from sonrt_tools.evaluation.campaign import CampaignResults, CampaignSettings, summarize
from sonrt_tools.evaluation.report import PLOTS, load_results, report_markdown, write_results
from tests.sonrt_tools.evaluation.test_campaign import TARGET, record


def results(records, complete=True) -> CampaignResults:
    settings = CampaignSettings(
        trials=len(records),
        seed=1,
        disturb_rate=0.25,
        slip_rate=0.25,
        target=TARGET,
        api="http://cell",
        started_cell=False,
    )
    return CampaignResults(
        run="unit",
        settings=settings,
        started_at=0.0,
        finished_at=1.0,
        complete=complete,
        trials=records,
        summary=summarize(records),
    )


def campaign():
    return results(
        [
            record(0),
            record(1, fault="disturb", replans=1, fault_applied=True, fault_detail="a person moved R 5->0"),
            record(
                2,
                fault="slip",
                state="failed",
                truth=["R", None, "B", None, None, None],
                fault_applied=True,
                job_error="book(s) G left the shelf",
                recording="/nowhere/job2.rrd",
                timeline=["grasping: closing", "failed: book(s) G left the shelf"],
            ),
        ]
    )


def test_files_are_written_and_results_round_trip(tmp_path):
    written = campaign()
    write_results(written, tmp_path)
    assert load_results(tmp_path) == written
    for name in PLOTS.values():
        image = matplotlib.image.imread(tmp_path / name)
        assert image.shape[0] > 100 and image.shape[1] > 100
    assert (tmp_path / "report.md").read_text() == report_markdown(written)


def test_report_states_rates_paper_and_every_failure():
    text = report_markdown(campaign())
    assert "trials run: **3** of 3 requested (complete)" in text
    assert "| all | 2/3 = 66.7% |" in text
    assert "| clean | 1/1 = 100.0% |" in text and "| grasp slips, fault applied in 1 | 0/1 = 0.0% |" in text
    assert "9/10 = 90.0%" in text and "96%" in text  # the paper's claim and what its own count gives
    assert "SILENT FAILURE" not in text and "silent failures (job `succeeded`, truth differs): **0**" in text
    assert "trial #2 (grasp slips), job `job2`: job failed: book(s) G left the shelf" in text
    assert "`/nowhere/job2.rrd` (not written" in text
    assert "a person moved R 5->0" in text
    assert "  2. failed: book(s) G left the shelf" in text  # the failed job's own account


def test_a_silent_failure_is_reported_loudly_and_an_early_stop_is_said():
    text = report_markdown(results([record(0), record(1, truth=["G", "R", "B", None, None, None])], complete=False))
    assert "## !!! 1 SILENT FAILURE(S)" in text
    assert "- **SILENT** trial #1 (clean)" in text
    assert "INCOMPLETE" in text


def test_an_empty_campaign_still_reports(tmp_path):
    write_results(results([], complete=False), tmp_path)
    assert "trials run: **0**" in (tmp_path / "report.md").read_text()
