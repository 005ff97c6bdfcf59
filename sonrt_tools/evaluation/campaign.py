"""Trial bookkeeping and the campaign's statistics: pure, no I/O.

A campaign is N trials. Each trial has a seeded random layout and at most one fault:
- `disturb`: a person moves a book between two moves;
- `slip`: the first grasp slips as the book is lifted (`--slip-when transfer`: drops it in transfer);
- `anytime`: a person moves a book at a random moment of the job (while the arm approaches, carries or
  inserts; half the time into the slot the arm is carrying a book to);
- `take`: a person takes a book off the shelf at a random moment;
- `knock`: a person knocks a standing book over in its slot at a random moment;
- `drop`: the first grasp drops its book in transfer (the paper's failure), where physics puts it;
- `kill`: a service (perception, sorter, motion, recorder or the executive) is SIGKILLed at a random moment;
- `frames`: the next two camera frames from a random moment on never arrive;
- `noise`: the next two frames from a random moment on carry a burst of heavy depth noise (5 cm at 1 m);
- `add`: a person puts a book the cell does not own into an empty slot at a random moment: one more R,
  or a grey one (a color no class has).
Where only a person can fix what happened (a book off the shelf or lying, an executive restarted), the
evaluation plays that person: after a seeded delay it puts things right and resumes the job.
A trial succeeds only when the job says `succeeded` and the simulator's truth equals the target; a job
that says `succeeded` while truth differs is a *silent* failure, the worst outcome a cell can have.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, computed_field
from scipy.stats import binomtest

from schemas.common import Token, shelf_text
from schemas.executive import JobState
from schemas.sorter import matches_target
from schemas.target import TargetToken

Fault = Literal["none", "disturb", "slip", "anytime", "take", "knock", "drop", "kill", "frames", "noise", "add"]
Outcome = Literal["success", "failure", "silent_failure"]
FAULTS: tuple[Fault, ...] = (
    "none",
    "disturb",
    "slip",
    "anytime",
    "take",
    "knock",
    "drop",
    "kill",
    "frames",
    "noise",
    "add",
)
# the services a `kill` trial may kill (sim_arm stands in for the robot: it is never restarted)
KILLABLE = ("perception", "sorter", "motion", "recorder", "executive")


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid")


class TrialSpec(_Record):
    """What one trial does, decided before the campaign starts (so a campaign is reproducible)."""

    index: int = Field(ge=0)
    layout_seed: int = Field(ge=0, description="the simulator's seeded random layout")
    fault: Fault = "none"
    fault_seed: int = Field(0, ge=0, description="which book the person moves, and where; when; which service dies")


class TrialRecord(_Record):
    """What happened in one trial, with the job's own figures beside the simulator's truth."""

    # results.json carries the computed outcome and reason too; reading it back recomputes them
    model_config = ConfigDict(extra="ignore")

    spec: TrialSpec
    target: list[TargetToken]
    initial_truth: list[Token] | None = None
    final_truth: list[Token] | None = None
    books_off_slots: list[str] = Field(
        default_factory=list, description="truth: books in no slot at the end, and where"
    )
    job_id: str | None = None
    job_state: JobState | None = None
    job_error: str | None = None
    fault_applied: bool = False
    fault_detail: str | None = Field(None, description="what was injected, or why it could not be")
    lower_bound: int | None = Field(None, description="the sorter's proven fewest moves from the initial truth")
    paper_greedy_moves: int | None = Field(None, description="moves of the paper's greedy planner; None if it fails")
    first_plan_moves: int | None = Field(None, description="moves in the job's first plan")
    moves_planned: int = 0
    moves_done: int = 0
    replans: int = 0
    grasp_retries: int = 0
    place_retries: int = 0
    scans: int = 0
    recalibrations: int = Field(0, description="calibrations a drift alarm started during the job")
    drift_alarms: int = 0
    max_mount_shift_mm: float = Field(0.0, description="the largest median book shift the job's scans measured")
    calibration_error_mm: float | None = Field(
        None, description="truth: the mount in force after the trial against the real one [mm]"
    )
    calibration_error_deg: float | None = None
    robot_motion_s: float = 0.0
    move_motion_s: list[float] = Field(default_factory=list, description="robot motion time of each move [sim s]")
    arm_contacts: list[str] = Field(
        default_factory=list, description="truth: arm part-thing pairs that touched in the trial"
    )
    max_tracking_error: float = Field(
        0.0, description="truth: the servos' worst joint tracking error in the trial [rad]"
    )
    wall_s: float = 0.0
    recovery_s: float | None = Field(
        None, description="wall time from the fault to the job's end, person's help included"
    )
    helped: int = Field(0, description="times the simulated person helped (a needs_help or an interrupted job resumed)")
    help_reasons: list[str] = Field(default_factory=list, description="what the job said it needed a person for")
    recording: str | None = Field(None, description="the job's recording file, if the recorder wrote one")
    error: str | None = Field(None, description="the evaluation itself could not finish the trial")
    timeline: list[str] = Field(default_factory=list, description="a failed trial's job events: 'phase: reason'")

    @property
    def truth_matches(self) -> bool:
        return self.final_truth is not None and matches_target(self.final_truth, self.target)

    @computed_field
    @property
    def outcome(self) -> Outcome:
        return outcome_of(self.job_state, self.truth_matches)

    @computed_field
    @property
    def reason(self) -> str | None:
        return failure_reason(self)


def outcome_of(job_state: JobState | None, truth_matches: bool) -> Outcome:
    if job_state == "succeeded":
        return "success" if truth_matches else "silent_failure"
    return "failure"


def failure_reason(record: TrialRecord) -> str | None:
    """Why a trial is not a success, in one line; None for a success."""
    if record.outcome == "success":
        return None
    truth = f"truth {shelf_text(record.final_truth)}, target {shelf_text(record.target)}"
    if record.books_off_slots:
        truth += "; in no slot: " + "; ".join(record.books_off_slots)
    if record.error:
        return f"evaluation error: {record.error} ({truth})"
    if record.outcome == "silent_failure":
        return f"SILENT: the job says succeeded but {truth}"
    state = record.job_state or "no job"
    return f"job {state}: {record.job_error or 'no error given'} ({truth})"


def plan_trials(
    trials: int, seed: int, disturb_rate: float = 0.0, slip_rate: float = 0.0, **rates: float
) -> list[TrialSpec]:
    """N trial specs from one seed: random layouts, and each fault (`rates`: the other kinds by name) in
    exactly round(rate * N) trials (disjoint, at seeded random positions)."""
    if trials < 0:
        raise ValueError(f"trials must be >= 0, got {trials}")
    shares = {"disturb": disturb_rate, "slip": slip_rate, **rates}
    for name, rate in shares.items():
        if name not in FAULTS or name == "none":
            raise ValueError(f"no fault {name!r}: one of {', '.join(FAULTS[1:])}")
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"{name} rate must be in [0, 1], got {rate}")
    if sum(shares.values()) > 1.0 + 1e-9:
        raise ValueError(f"the fault rates add up to {sum(shares.values()):g} > 1: a trial has one fault at most")
    rng = np.random.default_rng(seed)
    layout_seeds = rng.integers(0, 2**31 - 1, size=trials)
    fault_seeds = rng.integers(0, 2**31 - 1, size=trials)
    order = list(rng.permutation(trials))
    faults: list[Fault] = ["none"] * trials
    for name in FAULTS[1:]:  # a fixed order: the same seed gives the same trials whatever the flags' order
        count = min(round(shares.get(name, 0.0) * trials), len(order))
        for position in order[:count]:
            faults[int(position)] = name
        order = order[count:]
    return [
        TrialSpec(index=i, layout_seed=int(layout_seeds[i]), fault=faults[i], fault_seed=int(fault_seeds[i]))
        for i in range(trials)
    ]


def choose_disturbance(layout: Sequence[Token], seed: int, keep: Sequence[int] = ()) -> tuple[int, int] | None:
    """A person's move (src, dst): a seeded random book, not in a slot of `keep` (e.g. the one the robot
    just placed), to a seeded random empty slot; None when there is no such book or no empty slot."""
    sources = [k for k, s in enumerate(layout) if s is not None and k not in keep]
    empties = [k for k, s in enumerate(layout) if s is None]
    if not sources or not empties:
        return None
    rng = np.random.default_rng(seed)
    return int(rng.choice(sources)), int(rng.choice(empties))


# Statistics ----------------------------------------------------------------------------------------


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (sound at 0% and 100%, unlike the normal one)."""
    if n <= 0:
        return (0.0, 1.0)
    if not 0 <= successes <= n:
        raise ValueError(f"successes {successes} outside 0..{n}")
    interval = binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(interval.low), float(interval.high))


class Rate(_Record):
    successes: int
    trials: int
    rate: float | None
    ci95: tuple[float, float]

    @classmethod
    def of(cls, successes: int, trials: int) -> Rate:
        return cls(
            successes=successes,
            trials=trials,
            rate=successes / trials if trials else None,
            ci95=wilson_interval(successes, trials),
        )

    def text(self) -> str:
        if not self.trials:
            return "no trials"
        lo, hi = self.ci95
        return f"{self.successes}/{self.trials} = {100 * self.rate:.1f}% (95% CI {100 * lo:.1f}-{100 * hi:.1f}%)"


class Spread(_Record):
    count: int
    mean: float | None
    median: float | None
    p90: float | None
    max: float | None
    total: float

    @classmethod
    def of(cls, values: Sequence[float]) -> Spread:
        values = sorted(float(v) for v in values)
        if not values:
            return cls(count=0, mean=None, median=None, p90=None, max=None, total=0.0)
        return cls(
            count=len(values),
            mean=statistics.fmean(values),
            median=statistics.median(values),
            p90=float(np.percentile(values, 90)),
            max=values[-1],
            total=float(sum(values)),
        )


class Failure(_Record):
    index: int
    timeline: list[str] = Field(default_factory=list)
    fault: Fault
    outcome: Outcome
    job_id: str | None
    reason: str
    recording: str | None


class Summary(_Record):
    """The campaign's figures, computed from the trial records only."""

    trials: int
    overall: Rate
    by_fault: dict[str, Rate]
    faults_applied: dict[str, int]
    silent_failures: int
    job_agrees_with_truth: int = Field(description="trials where the job's verdict equals truth's")
    at_minimum: int = Field(description="trials whose first plan had exactly the proven fewest moves")
    with_minimum: int = Field(description="trials with both a first plan and a lower bound")
    clean_moves_done_at_minimum: int = Field(description="clean successful trials that moved exactly the minimum")
    clean_successes: int
    moves_above_minimum: int = Field(description="sum over trials of first-plan moves minus the lower bound")
    paper_greedy_feasible: int = Field(description="trials whose initial layout the paper's greedy planner can sort")
    paper_greedy_above_minimum: int = Field(description="of those, trials where it needs more than the minimum")
    paper_greedy_extra_moves: int = Field(description="sum of its moves beyond the minimum over those trials")
    wall_s: Spread
    robot_motion_s: Spread
    move_motion_s: Spread
    robot_s_per_move: Spread = Field(
        description="per trial with moves: its robot motion time (views, checks, fingers) / moves done"
    )
    trials_with_contacts: int = Field(0, description="trials in which the arm touched anything but the book it held")
    max_tracking_error: float = Field(0.0, description="the servos' worst joint tracking error over the campaign [rad]")
    recovery_s: dict[str, Spread] = Field(
        default_factory=dict, description="per fault kind: wall time from the fault to the job's end"
    )
    robot_motion_by_fault: dict[str, Spread] = Field(
        default_factory=dict, description="per fault kind: robot motion time per trial"
    )
    robot_s_lost: dict[str, Spread] = Field(
        default_factory=dict,
        description="per fault kind (trials it struck): robot motion time minus the clean trials' median for the same minimum moves",
    )
    needed_a_person: int = Field(
        0, description="trials where the job asked for a person (needs_help) or was interrupted and resumed"
    )
    jobs_left_unfinished: int = Field(0, description="trials whose job was lost or still running/needs_help at the end")
    replans: Spread
    grasp_retries: Spread
    place_retries: Spread
    recalibrations: Spread
    drift_alarms: Spread
    max_mount_shift_mm: Spread
    calibration_error_mm: Spread
    calibration_error_deg: Spread
    failures: list[Failure]


def summarize(records: Sequence[TrialRecord]) -> Summary:
    by_fault = {
        fault: Rate.of(sum(r.outcome == "success" for r in group), len(group))
        for fault in FAULTS
        if (group := [r for r in records if r.spec.fault == fault])
    }
    planned = [r for r in records if r.first_plan_moves is not None and r.lower_bound is not None]
    clean_ok = [r for r in records if r.spec.fault == "none" and r.outcome == "success"]
    greedy = [r for r in records if r.paper_greedy_moves is not None and r.lower_bound is not None]
    return Summary(
        trials=len(records),
        overall=Rate.of(sum(r.outcome == "success" for r in records), len(records)),
        by_fault=by_fault,
        faults_applied={f: sum(r.fault_applied for r in records if r.spec.fault == f) for f in by_fault if f != "none"},
        silent_failures=sum(r.outcome == "silent_failure" for r in records),
        job_agrees_with_truth=sum((r.job_state == "succeeded") == r.truth_matches for r in records),
        at_minimum=sum(r.first_plan_moves == r.lower_bound for r in planned),
        with_minimum=len(planned),
        clean_moves_done_at_minimum=sum(r.moves_done == r.lower_bound for r in clean_ok),
        clean_successes=len(clean_ok),
        moves_above_minimum=sum(r.first_plan_moves - r.lower_bound for r in planned),
        paper_greedy_feasible=len(greedy),
        paper_greedy_above_minimum=sum(r.paper_greedy_moves > r.lower_bound for r in greedy),
        paper_greedy_extra_moves=sum(r.paper_greedy_moves - r.lower_bound for r in greedy),
        wall_s=Spread.of([r.wall_s for r in records]),
        robot_motion_s=Spread.of([r.robot_motion_s for r in records]),
        move_motion_s=Spread.of([m for r in records for m in r.move_motion_s]),
        robot_s_per_move=Spread.of([r.robot_motion_s / r.moves_done for r in records if r.moves_done]),
        trials_with_contacts=sum(bool(r.arm_contacts) for r in records),
        max_tracking_error=max((r.max_tracking_error for r in records), default=0.0),
        recovery_s={
            f: Spread.of([r.recovery_s for r in records if r.spec.fault == f and r.recovery_s is not None])
            for f in FAULTS[1:]
            if any(r.spec.fault == f for r in records)
        },
        robot_motion_by_fault={
            f: Spread.of([r.robot_motion_s for r in records if r.spec.fault == f]) for f in by_fault
        },
        robot_s_lost=robot_time_lost(records),
        needed_a_person=sum(r.helped > 0 for r in records),
        jobs_left_unfinished=sum(r.job_state not in ("succeeded", "failed", "cancelled") for r in records),
        replans=Spread.of([r.replans for r in records]),
        grasp_retries=Spread.of([r.grasp_retries for r in records]),
        place_retries=Spread.of([r.place_retries for r in records]),
        recalibrations=Spread.of([r.recalibrations for r in records]),
        drift_alarms=Spread.of([r.drift_alarms for r in records]),
        max_mount_shift_mm=Spread.of([r.max_mount_shift_mm for r in records]),
        calibration_error_mm=Spread.of([r.calibration_error_mm for r in records if r.calibration_error_mm is not None]),
        calibration_error_deg=Spread.of(
            [r.calibration_error_deg for r in records if r.calibration_error_deg is not None]
        ),
        failures=_failures(records),
    )


def _failures(records: Sequence[TrialRecord]) -> list[Failure]:
    """The trials that did not succeed, with what to look at for each."""
    return [
        Failure(
            index=r.spec.index,
            fault=r.spec.fault,
            outcome=r.outcome,
            job_id=r.job_id,
            reason=r.reason or "",
            recording=r.recording,
            timeline=r.timeline,
        )
        for r in records
        if r.outcome != "success"
    ]


def robot_time_lost(records: Sequence[TrialRecord]) -> dict[str, Spread]:
    """Per fault kind, over the trials it struck: each trial's robot motion time minus the median of the
    clean successful trials that needed the same minimum number of moves (trials with no such clean
    trial are left out)."""
    clean: dict[int, list[float]] = {}
    for r in records:
        if r.spec.fault == "none" and r.outcome == "success" and r.lower_bound is not None:
            clean.setdefault(r.lower_bound, []).append(r.robot_motion_s)
    baseline = {moves: statistics.median(times) for moves, times in clean.items()}
    lost: dict[str, list[float]] = {}
    for r in records:
        if r.spec.fault != "none" and r.fault_applied and r.lower_bound in baseline:
            lost.setdefault(r.spec.fault, []).append(r.robot_motion_s - baseline[r.lower_bound])
    return {fault: Spread.of(values) for fault, values in lost.items()}


class CampaignSettings(_Record):
    trials: int
    seed: int
    disturb_rate: float
    slip_rate: float
    fault_rates: dict[str, float] = Field(default_factory=dict, description="the other fault kinds' shares")
    slip_when: Literal["lift", "transfer"] = "lift"
    target: list[TargetToken]
    depth_noise: float | None = None
    camera_offset_xyz: tuple[float, float, float] | None = None
    camera_offset_rpy: tuple[float, float, float] | None = None
    forget_calibration: bool = Field(
        False, description="every trial started from cell.yaml's camera mount (the calibration removed)"
    )
    api: str
    started_cell: bool


class CampaignResults(_Record):
    """results.json: the settings, every trial's record, and the summary computed from them."""

    run: str
    settings: CampaignSettings
    started_at: float
    finished_at: float | None = None
    complete: bool = Field(description="false while running, or when the campaign stopped early")
    stopped_because: str | None = None
    trials: list[TrialRecord]
    summary: Summary
