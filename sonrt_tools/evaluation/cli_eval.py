"""`sonrt eval --trials N --seed S [--disturb-rate P] [--slip-rate P] [--noise M] [--camera-offset X,Y,Z]
[--camera-rpy R,P,Y] [--forget-calibration] [--start-cell]`.

Runs a campaign of trials against a running cell (`sonrt up`), or against one it starts itself on free
ports (`--start-cell`), and writes eval/<run>/: report.md, results.json and PNG plots, rewritten after
every trial. Exits 0 only when every trial succeeded.
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

from schemas.common import shelf_text

if TYPE_CHECKING:
    from sonrt_tools.evaluation.campaign import CampaignResults, CampaignSettings, TrialRecord, TrialSpec
    from sonrt_tools.evaluation.trials import CellClient

# The campaign's modules (scipy, matplotlib: about 1.6 s) are imported when a campaign runs, not when the
# CLI builds its parser: every `sonrt` command, each service's `sonrt run` included, builds it.

DEFAULT_API = "http://127.0.0.1:8080"
MOMENT_FAULTS = {
    "anytime": "a person moves a book at a random moment (approach, carry, insert; half the time into the slot the arm heads for)",
    "take": "a person takes a book off the shelf at a random moment (and puts it back when the job asks)",
    "knock": "a person knocks a standing book over at a random moment (and sets it upright when the job asks)",
    "drop": "the first grasp drops its book in transfer, where physics puts it (the paper's failure)",
    "kill": "a random service (perception, sorter, motion, recorder, executive) is SIGKILLed at a random moment (needs --start-cell)",
    "frames": "the next 2 camera frames from a random moment on never arrive",
    "noise": "the next 2 camera frames from a random moment on carry a burst of heavy depth noise",
    "add": "a person puts a book the cell does not own (one more R, or a grey one) into an empty slot at a random moment",
}
DEFAULT_OUT = Path("eval")


def run_campaign(
    cell: CellClient,
    specs: list[TrialSpec],
    settings: CampaignSettings,
    folder: Path,
    run: str,
    say: Callable[[str], None] = print,
) -> CampaignResults:
    """Every trial in order, the files rewritten after each; a cell that stops answering ends the campaign."""
    from sonrt_tools.evaluation.campaign import CampaignResults, summarize
    from sonrt_tools.evaluation.report import write_results
    from sonrt_tools.evaluation.trials import CellGone, run_trial

    results = CampaignResults(
        run=run, settings=settings, started_at=time.time(), complete=False, trials=[], summary=summarize([])
    )
    records = results.trials  # the model's own list (pydantic copies the one it is given)
    sensor = {
        k: v
        for k, v in (
            ("depth_noise", settings.depth_noise),
            ("camera_mount_offset_xyz", settings.camera_offset_xyz),
            ("camera_mount_offset_rpy", settings.camera_offset_rpy),
        )
        if v is not None
    }
    try:
        if sensor:
            before = cell.fault()
            cell.fault(**sensor)
        for spec in specs:
            try:
                record = run_trial(cell, spec, settings.target, settings.slip_when, settings.forget_calibration)
            except CellGone as exc:
                results.stopped_because = f"the cell stopped answering in trial {spec.index}: {exc}"
                say(results.stopped_because)
                break
            records.append(record)
            results.summary = summarize(records)
            write_results(results, folder)
            say(_trial_line(record, results))
        else:
            results.complete = True
    except (KeyboardInterrupt, SystemExit) as exc:
        results.stopped_because = f"interrupted ({type(exc).__name__}) after {len(records)} trials"
        raise
    finally:
        if sensor and "stopped answering" not in (results.stopped_because or ""):
            cell.fault(**{k: getattr(before, k) for k in sensor})  # leave the cell's sensors as we found them
        results.finished_at = time.time()
        results.summary = summarize(records)
        write_results(results, folder)
    return results


def _kill_service(started, name: str) -> str | None:
    """SIGKILL the cell's `name` service (its supervisor restarts it); None when it is not running now."""
    pid = started.service_pid(name)
    if pid is None:
        return None
    os.kill(pid, signal.SIGKILL)
    return f"SIGKILLed {name} (pid {pid})"


def _stop(signum, _frame) -> None:
    raise SystemExit(128 + signum)


def _trial_line(r: TrialRecord, results: CampaignResults) -> str:
    s = results.summary
    verdict = {"success": "ok", "failure": "FAILED", "silent_failure": "SILENT FAILURE"}[r.outcome]
    return (
        f"trial #{r.spec.index:<3d} ({len(results.trials)}/{results.settings.trials}) {r.spec.fault:<7} {shelf_text(r.initial_truth):<11} -> "
        f"{verdict:<14} job {r.job_state or '-':<9} truth {shelf_text(r.final_truth):<11} moves {r.moves_done} "
        f"(min {r.lower_bound}) replans {r.replans} retries {r.grasp_retries} recal {r.recalibrations} wall {r.wall_s:5.1f} s"
        f"   [{s.overall.successes}/{s.trials} ok]" + (f"\n    {r.reason}" if r.reason else "")
    )


def _triple(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}") from None
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    return values  # type: ignore[return-value]


def _rate(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a share of trials is in [0, 1], got {text}")
    return value


def _target(text: str):
    from schemas.common import parse_shelf

    try:
        return parse_shelf(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def configure(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--trials", type=int, required=True, help="how many trials")
    parser.add_argument("--seed", type=int, default=0, help="seeds the layouts and which trials get which fault")
    parser.add_argument(
        "--disturb-rate", type=_rate, default=0.0, help="share of trials where a person moves a book mid-job"
    )
    parser.add_argument("--slip-rate", type=_rate, default=0.0, help="share of trials whose first grasp slips")
    parser.add_argument(
        "--slip-when",
        choices=["lift", "transfer"],
        default="lift",
        help="lift: an incomplete grasp slips out as the book is lifted (default); "
        "transfer: the book drops once out of its slot (the paper's failure)",
    )
    for name, what in MOMENT_FAULTS.items():
        parser.add_argument(f"--{name}-rate", type=_rate, default=0.0, help=f"share of trials where {what}")
    parser.add_argument(
        "--noise", type=float, default=None, metavar="M", help="extra depth noise std at 1 m [m], whole campaign"
    )
    parser.add_argument(
        "--camera-offset", type=_triple, default=None, metavar="X,Y,Z", help="camera mount miscalibration [m]"
    )
    parser.add_argument(
        "--camera-rpy", type=_triple, default=None, metavar="R,P,Y", help="camera mount miscalibration [rad]"
    )
    parser.add_argument(
        "--forget-calibration",
        action="store_true",
        help="remove the cell's calibration before every trial, so each one starts from cell.yaml's camera mount "
        "(with --camera-offset: every trial must notice the drift and recalibrate)",
    )
    parser.add_argument("--target", type=_target, default=None, help="e.g. R,G,B,_,_,_ (default: the cell config's)")
    parser.add_argument("--api", default=DEFAULT_API, help="the executive's REST API of a running cell")
    parser.add_argument(
        "--zenoh", default=None, metavar="ENDPOINT", help="the cell's router (default SONRT_ZENOH_CONNECT)"
    )
    parser.add_argument(
        "--recordings", type=Path, default=None, help="the running cell's recordings folder, to name each job's file"
    )
    parser.add_argument(
        "--start-cell", action="store_true", help="start `sonrt up` on free ports for this campaign, stop it after"
    )
    parser.add_argument("--no-recorder", action="store_true", help="with --start-cell: every service but the recorder")
    parser.add_argument("--run", default=None, help="the run's name (default: a timestamp)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="runs go in OUT/<run>/")
    parser.set_defaults(func=cmd_eval)
    return parser


def add_eval_command(subparsers) -> argparse.ArgumentParser:
    """Hook `sonrt eval` into the `sonrt` command's subparsers."""
    return configure(subparsers.add_parser("eval", help="run a campaign of trials and write eval/<run>/ (sim only)"))


def cmd_eval(args: argparse.Namespace) -> int:
    from sonrt.config import load_cell_config
    from sonrt_tools.evaluation.campaign import CampaignSettings, plan_trials
    from sonrt_tools.evaluation.trials import CellGone, connected
    from sonrt_tools.harness import CellNotReady, started_cell

    try:
        rates = {name: getattr(args, f"{name}_rate") for name in MOMENT_FAULTS if getattr(args, f"{name}_rate")}
        specs = plan_trials(args.trials, args.seed, args.disturb_rate, args.slip_rate, **rates)
    except ValueError as exc:
        print(f"sonrt eval: {exc}", file=sys.stderr)
        return 2
    # SIGTERM (kill, nohup'ed runs) stops like Ctrl-C: the report is written and a started cell stopped
    signal.signal(signal.SIGTERM, _stop)
    run = args.run or time.strftime("%Y%m%d-%H%M%S")
    folder = args.out / run
    target = args.target if args.target is not None else list(load_cell_config().default_target)
    with ExitStack() as stack:
        api, endpoint, cell_name, recordings, kill, token = args.api, args.zenoh, None, args.recordings, None, None
        try:
            if args.start_cell:
                from sonrt_tools.runner import available_services

                services = [s for s in available_services() if s != "recorder"] if args.no_recorder else []
                print(f"sonrt eval: starting a cell (log {folder / 'cell.log'})", flush=True)
                started = stack.enter_context(started_cell(folder, services, cell=f"eval{os.getpid()}"))
                api, endpoint, cell_name = started.api, started.endpoint, started.cell
                recordings = None if args.no_recorder else started.recordings
                kill = functools.partial(_kill_service, started)
                token = started.token
            client = stack.enter_context(connected(api, endpoint, cell_name, recordings, kill, token))
        except (CellGone, CellNotReady, ConnectionError) as exc:
            print(f"sonrt eval: {exc}", file=sys.stderr)
            return 1
        settings = CampaignSettings(
            trials=args.trials,
            seed=args.seed,
            disturb_rate=args.disturb_rate,
            slip_rate=args.slip_rate,
            fault_rates=rates,
            slip_when=args.slip_when,
            target=target,
            depth_noise=args.noise,
            camera_offset_xyz=args.camera_offset,
            camera_offset_rpy=args.camera_rpy,
            forget_calibration=args.forget_calibration,
            api=api,
            started_cell=args.start_cell,
        )
        print(f"sonrt eval: {args.trials} trials against {api}; writing {folder}/", flush=True)
        results = run_campaign(client, specs, settings, folder, run, say=lambda line: print(line, flush=True))
    s = results.summary
    print(
        f"\n{s.overall.text()}; silent failures {s.silent_failures}; first plan at the minimum {s.at_minimum}/{s.with_minimum}"
    )
    print(f"report: {folder / 'report.md'}")
    return 0 if results.complete and s.overall.successes == s.trials else 1


def main(argv: list[str] | None = None) -> int:
    parser = configure(argparse.ArgumentParser(prog="sonrt eval", description=__doc__))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
