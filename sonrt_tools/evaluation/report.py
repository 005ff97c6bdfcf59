"""A campaign's files: results.json (settings, every trial, the summary), report.md and PNG plots.

Everything here is computed from the trial records, so the report can be rewritten after every trial
(a campaign stopped early still leaves a consistent report of the trials it ran).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")  # headless: files only, never a window

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from schemas.common import shelf_text  # noqa: E402
from sonrt_tools.evaluation.campaign import (  # noqa: E402
    FAULTS,
    CampaignResults,
    Rate,
    Spread,
    Summary,
    TrialRecord,
)

# The paper (reference/sonrt-paper.txt, results): 10 runs, target [R, G, B, None, None, None].
PAPER_TRIALS = 10
PAPER_FAILURES = 1
PAPER_CLAIMED_RATE = 0.96
PAPER_FAILURE = "one book dropped mid-transfer: a miscalibrated camera-to-base transform offset the grasp laterally"
PAPER_NOTES = (
    "no grasp verification (a dropped book goes unnoticed until the final check)",
    "a greedy, non-minimal move planner",
    "10 runs with randomized placements; only clean runs (no person, no injected faults)",
)

FAULT_LABELS = {
    "none": "clean",
    "disturb": "person moves a book",
    "slip": "grasp slips",
    "anytime": "person moves a book at any moment",
    "take": "person takes a book away",
    "knock": "person knocks a book over",
    "drop": "book dropped in transfer",
    "kill": "a service SIGKILLed",
    "frames": "camera frames lost",
    "noise": "a depth noise burst",
    "add": "person adds a book (R or no known color)",
}
PLOTS = {
    "success": "success_rate.png",
    "moves": "moves_vs_minimum.png",
    "motion": "motion_per_move.png",
    "wall": "wall_per_trial.png",
    "recovery": "replans_retries.png",
}


def write_results(results: CampaignResults, folder: Path) -> None:
    """results.json, report.md and the plots into `folder`."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "results.json").write_text(results.model_dump_json(indent=2))
    plot(results.trials, results.summary, folder)
    (folder / "report.md").write_text(report_markdown(results))


def load_results(folder: Path) -> CampaignResults:
    return CampaignResults.model_validate_json((folder / "results.json").read_text())


# report.md -----------------------------------------------------------------------------------------


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}%"


def _spread(s: Spread, unit: str = "", digits: int = 1) -> str:
    if not s.count:
        return "-"
    unit = f" {unit}" if unit else ""
    return (
        f"median {s.median:.{digits}f}{unit}, mean {s.mean:.{digits}f}, p90 {s.p90:.{digits}f}, "
        f"max {s.max:.{digits}f} (n={s.count})"
    )


def report_markdown(results: CampaignResults) -> str:
    s, settings = results.summary, results.settings
    paper = Rate.of(PAPER_TRIALS - PAPER_FAILURES, PAPER_TRIALS)
    lines = [f"# Evaluation campaign `{results.run}`", ""]
    status = "complete" if results.complete else f"INCOMPLETE: {results.stopped_because or 'still running'}"
    lines += [
        f"- trials run: **{s.trials}** of {settings.trials} requested ({status})",
        f"- seed {settings.seed}; disturbed share {settings.disturb_rate:g}, slip share {settings.slip_rate:g}"
        + "".join(f", {name} share {rate:g}" for name, rate in settings.fault_rates.items())
        + " "
        f"(slips {'as the book is lifted' if settings.slip_when == 'lift' else 'in transfer'}); "
        f"target `{shelf_text(settings.target)}`",
        f"- sensor faults for the whole campaign: depth noise {settings.depth_noise or 0:g} m at 1 m, "
        f"camera mount offset {settings.camera_offset_xyz or (0, 0, 0)} m, rpy {settings.camera_offset_rpy or (0, 0, 0)} rad"
        + (
            "; the calibration removed before every trial (each starts from cell.yaml's mount)"
            if settings.forget_calibration
            else ""
        ),
        f"- cell: {settings.api}" + (" (started for this campaign)" if settings.started_cell else ""),
        "",
    ]
    if s.silent_failures:
        lines += [
            f"## !!! {s.silent_failures} SILENT FAILURE(S): the job said `succeeded` while the shelf was wrong !!!",
            "",
        ]
    lines += ["## Success", "", "| trials | success | 95% CI (Wilson) |", "|---|---|---|"]
    lines.append(f"| all | {s.overall.successes}/{s.overall.trials} = {_pct(s.overall.rate)} | {_ci(s.overall)} |")
    for fault in FAULTS:
        if fault in s.by_fault:
            r = s.by_fault[fault]
            applied = f", fault applied in {s.faults_applied[fault]}" if fault in s.faults_applied else ""
            lines.append(f"| {FAULT_LABELS[fault]}{applied} | {r.successes}/{r.trials} = {_pct(r.rate)} | {_ci(r)} |")
    if s.recovery_s:
        lines += [
            "",
            "## Recovery per fault kind",
            "",
            "| fault | trials (struck) | wall s from the fault to the job's end: median | p90 | robot s lost: median | p90 |",
            "|---|---|---|---|---|---|",
        ]
        for fault, spread in s.recovery_s.items():
            lost = s.robot_s_lost.get(fault)
            lines.append(
                f"| {FAULT_LABELS[fault]} | {s.by_fault[fault].trials} ({s.faults_applied.get(fault, 0)}) | {_num(spread.median)} | "
                f"{_num(spread.p90)} | {_num(lost.median if lost else None)} | {_num(lost.p90 if lost else None)} |"
            )
        lines += [
            "",
            "Robot s lost: the trial's robot motion time minus the median of the clean trials that needed the same minimum number of moves.",
        ]
    lines += [
        "",
        f"- trials that needed the (simulated) person: {s.needed_a_person}; jobs lost or left unfinished: {s.jobs_left_unfinished}",
        f"- silent failures (job `succeeded`, truth differs): **{s.silent_failures}**",
        f"- the job's verdict agrees with simulator truth in {s.job_agrees_with_truth}/{s.trials} trials",
        "",
        "## Ours beside the paper",
        "",
        "| | paper | ours |",
        "|---|---|---|",
        f"| trials | {PAPER_TRIALS} clean | {s.trials} ({_mix(s)}) |",
        f"| success | claims {PAPER_CLAIMED_RATE:.0%}; with {PAPER_FAILURES} failure in {PAPER_TRIALS} runs that is "
        f"{paper.successes}/{paper.trials} = {_pct(paper.rate)} (95% CI {_ci(paper)}) | {s.overall.text()} |",
        f"| failures | {PAPER_FAILURES}: {PAPER_FAILURE} | {len(s.failures)} (listed below, each with its reason) |",
        "| grasp verification | none | gripper width after the lift, in-hand check in transfer, scan after every place |",
        f"| planner | greedy, not minimal | minimal: first plan = proven minimum in {s.at_minimum}/{s.with_minimum} trials |",
        f"| the paper's greedy on our layouts | - | sorts {s.paper_greedy_feasible}/{s.trials}; above the minimum in "
        f"{s.paper_greedy_above_minimum}, {s.paper_greedy_extra_moves} extra moves in all |",
        "",
        "The paper's 96% cannot be a share of 10 runs (one failure in ten is 90%); we quote both.",
        "Paper caveats: " + "; ".join(PAPER_NOTES) + ".",
        "",
        "## Moves",
        "",
        f"- first plan = the sorter's proven minimum (lower bound for the initial truth) in **{s.at_minimum}/{s.with_minimum}** "
        f"trials; moves above the minimum in all first plans: {s.moves_above_minimum}",
        f"- clean successful trials that moved exactly the minimum: {s.clean_moves_done_at_minimum}/{s.clean_successes}",
        "",
        "## Times and recovery",
        "",
        f"- wall time per trial (the job accepted to the job ended): {_spread(s.wall_s, 's')}",
        f"- robot motion time per trial (sim): {_spread(s.robot_motion_s, 's')}",
        f"- robot motion time per move (sim): {_spread(s.move_motion_s, 's')}",
        f"- robot time per move over whole jobs (sim; views, checks and fingers included): {_spread(s.robot_s_per_move, 's')}",
        f"- trials in which the arm touched anything but the book it held: {s.trials_with_contacts}; "
        f"the servos' worst tracking error: {s.max_tracking_error:.4f} rad",
        f"- re-plans per trial: {_spread(s.replans, digits=2)}; total {s.replans.total:.0f}",
        f"- grasp retries per trial: {_spread(s.grasp_retries, digits=2)}; total {s.grasp_retries.total:.0f}",
        f"- carries stopped by the collision reflex and tried again: total {s.place_retries.total:.0f}",
        "",
        "## Camera mount",
        "",
        f"- drift alarms per trial: {_spread(s.drift_alarms, digits=2)}; total {s.drift_alarms.total:.0f} "
        f"(trials with one: {sum(r.drift_alarms > 0 for r in results.trials)})",
        f"- recalibrations per trial: {_spread(s.recalibrations, digits=2)}; total {s.recalibrations.total:.0f}",
        f"- largest median book shift a scan measured, per trial: {_spread(s.max_mount_shift_mm, 'mm', digits=1)}",
        f"- the mount in force after each trial against the real one (truth): {_spread(s.calibration_error_mm, 'mm', digits=2)}; "
        f"{_spread(s.calibration_error_deg, 'deg', digits=3)}",
        "",
        "## Plots",
        "",
    ]
    lines += [f"![{name}]({file})" for name, file in PLOTS.items()]
    lines += ["", "## Failures", ""]
    if not s.failures:
        lines.append("None.")
    for f in s.failures:
        loud = "**SILENT** " if f.outcome == "silent_failure" else ""
        lines.append(
            f"- {loud}trial #{f.index} ({FAULT_LABELS[f.fault]}), job `{f.job_id}`: {f.reason}; "
            f"recording: {_recording(f.recording)}"
        )
        if f.timeline:
            lines.append("  <details><summary>the job's events</summary>\n")
            lines += [f"  {k + 1}. {event}" for k, event in enumerate(f.timeline)]
            lines.append("  </details>")
    lines += [
        "",
        "## Trials",
        "",
        "| # | fault | initial | job | truth | moves (min, first plan) | replans | retries | recalibrations | max shift mm | wall s | fault detail |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results.trials:
        lines.append(
            f"| {r.spec.index} | {r.spec.fault} | `{shelf_text(r.initial_truth)}` | {r.job_state or 'error'} | "
            f"`{shelf_text(r.final_truth)}` | {r.moves_done} ({r.lower_bound}, {r.first_plan_moves}) | {r.replans} | "
            f"{r.grasp_retries} | {r.recalibrations} | {r.max_mount_shift_mm:.1f} | {r.wall_s:.1f} | {r.fault_detail or ''} |"
        )
    return "\n".join(lines) + "\n"


def _ci(rate: Rate) -> str:
    lo, hi = rate.ci95
    return f"{100 * lo:.1f}-{100 * hi:.1f}%"


def _mix(s: Summary) -> str:
    return ", ".join(f"{r.trials} {FAULT_LABELS[f]}" for f, r in s.by_fault.items())


def _recording(path: str | None) -> str:
    if path is None:
        return "none (the recorder's folder is not known for this cell)"
    return f"`{path}`" + ("" if Path(path).exists() else " (not written: was the recorder running?)")


# plots ---------------------------------------------------------------------------------------------


def plot(records: Sequence[TrialRecord], summary: Summary, folder: Path) -> None:
    _plot_success(summary, folder / PLOTS["success"])
    _plot_moves(records, folder / PLOTS["moves"])
    _plot_histogram(
        [m for r in records for m in r.move_motion_s], "robot motion time per move [sim s]", folder / PLOTS["motion"]
    )
    _plot_histogram([r.wall_s for r in records], "wall time per trial [s]", folder / PLOTS["wall"])
    _plot_recovery(records, folder / PLOTS["recovery"])


def _plot_success(summary: Summary, path: Path) -> None:
    labels, rates, errors = [], [], [[], []]
    bars = [("paper (9/10)", Rate.of(PAPER_TRIALS - PAPER_FAILURES, PAPER_TRIALS)), ("ours: all", summary.overall)]
    bars += [(f"ours: {FAULT_LABELS[f]}", summary.by_fault[f]) for f in FAULTS if f in summary.by_fault]
    for label, rate in bars:
        if not rate.trials:
            continue
        labels.append(f"{label}\nn={rate.trials}")
        rates.append(100 * rate.rate)
        errors[0].append(max(0.0, 100 * (rate.rate - rate.ci95[0])))  # rounding may put a bound a hair inside
        errors[1].append(max(0.0, 100 * (rate.ci95[1] - rate.rate)))
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.bar(labels, rates, yerr=errors, capsize=6, color=["#999999"] + ["#3060c0"] * (len(labels) - 1))
    ax.axhline(100 * PAPER_CLAIMED_RATE, color="#c03030", linestyle="--", label="paper's claimed 96%")
    ax.set_ylim(0, 105)
    ax.set_ylabel("success [%] with 95% Wilson CI")
    ax.legend(loc="lower right")
    _save(fig, path)


def _plot_moves(records: Sequence[TrialRecord], path: Path) -> None:
    """Per proven minimum, how many moves each trial's first plan, its execution and the paper's greedy
    took; points are sized and labelled by how many trials they stand for."""
    series = {
        "first plan": [(r.lower_bound, r.first_plan_moves) for r in records],
        "moves done": [(r.lower_bound, r.moves_done) for r in records],
        "paper's greedy": [(r.lower_bound, r.paper_greedy_moves) for r in records],
    }
    fig, ax = plt.subplots(figsize=(6, 4))
    top = 3
    for (label, pairs), marker, shift in zip(series.items(), ("o", "x", "s"), (-0.15, 0.0, 0.15)):
        counts = Counter((m, v) for m, v in pairs if m is not None and v is not None)
        if not counts:
            continue
        top = max(top, *(max(k) for k in counts))
        xs, ys = [m + shift for m, _ in counts], [v for _, v in counts]
        ax.scatter(xs, ys, s=[20 + 8 * n for n in counts.values()], marker=marker, alpha=0.6, label=label)
        for x, y, n in zip(xs, ys, counts.values()):
            ax.annotate(str(n), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.plot([0, top], [0, top], color="#999999", linestyle=":", label="= minimum")
    ax.set_xlabel("proven minimum moves (sorter lower bound)")
    ax.set_ylabel("moves (labels: trials)")
    ax.legend(loc="upper left")
    _save(fig, path)


def _plot_histogram(values: Sequence[float], label: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 4))
    if values:
        ax.hist(values, bins=min(30, max(5, len(values) // 3)), color="#3060c0")
    ax.set_xlabel(label)
    ax.set_ylabel("count")
    _save(fig, path)


def _plot_recovery(records: Sequence[TrialRecord], path: Path) -> None:
    """Re-plans and grasp retries per kind of trial: the total, over that kind's trial count."""
    kinds = [f for f in FAULTS if any(r.spec.fault == f for r in records)]
    fig, ax = plt.subplots(figsize=(6, 4))
    for offset, (label, value) in zip((-0.2, 0.2), (("re-plans", "replans"), ("grasp retries", "grasp_retries"))):
        totals = [sum(getattr(r, value) for r in records if r.spec.fault == f) for f in kinds]
        bars = ax.bar([k + offset for k in range(len(kinds))], totals, width=0.4, label=label)
        ax.bar_label(bars, fontsize=8)
    ax.set_xticks(
        range(len(kinds)), [f"{FAULT_LABELS[f]}\n{sum(r.spec.fault == f for r in records)} trials" for f in kinds]
    )
    ax.set_ylabel("total over the trials")
    ax.legend()
    _save(fig, path)


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
