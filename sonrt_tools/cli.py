"""The `sonrt` command."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from schemas.settings import ROUTER_ENDPOINT
from sonrt_tools.health import add_arguments as add_health_arguments
from sonrt_tools.health import run_health


def _cmd_up(args: argparse.Namespace) -> int:
    from sonrt_tools.launcher import up
    from sonrt_tools.runner import DRIVERS, available_services, cell_processes

    known = [*available_services(), *DRIVERS]
    unknown = [s for s in args.services if s not in known]
    if unknown:
        print(f"sonrt up: unknown service(s) {', '.join(unknown)}; available: {', '.join(known)}", file=sys.stderr)
        return 2
    fleet = None
    if args.cells is not None or args.fleet is not None:
        if args.services:
            print("sonrt up: a fleet runs every service: name no services with --cells or --fleet", file=sys.stderr)
            return 2
        from sonrt.fleet import load_fleet, numbered_fleet

        try:
            fleet = load_fleet(args.fleet) if args.fleet is not None else numbered_fleet(args.cells)
            for member in fleet.cells:  # each cell's config (its drivers among it), before anything starts
                cell_processes(member.cell_config)
        except (OSError, ValueError) as exc:
            print(f"sonrt up: {exc}", file=sys.stderr)
            return 2
    secure_dir = None
    if args.secure:
        from sonrt.config import cell_keys
        from sonrt_tools.secure import default_dir

        secure_dir = args.secure_dir or default_dir("fleet" if fleet is not None else cell_keys().cell)
    motion_pool = args.motion_pool or (min(len(fleet.ids), os.cpu_count() or 1) if fleet is not None else 1)
    services = args.services
    if not services:  # the cell's services, with the devices its config names
        try:
            services = cell_processes(None)
        except (OSError, ValueError) as exc:
            print(f"sonrt up: the cell config: {exc}", file=sys.stderr)
            return 2
    return up(services, endpoint=args.listen, secure_dir=secure_dir, fleet=fleet, motion_pool=motion_pool)


def _cmd_demo(args: argparse.Namespace) -> int:
    from sonrt_tools.demo import demo

    return demo(args.seed, args.target, args.listen, verbose=args.verbose)


def _cmd_secure_init(args: argparse.Namespace) -> int:
    from sonrt.config import cell_keys
    from sonrt_tools.secure import OPERATOR, ROUTER_CONFIG, client_config, default_dir, init

    others: list[str] = []
    if args.fleet is not None:
        from sonrt.fleet import load_fleet

        try:
            cell, *others = load_fleet(args.fleet).ids
        except ValueError as exc:
            print(f"sonrt secure init: {exc}", file=sys.stderr)
            return 2
    else:
        cell = args.cell or cell_keys().cell
    folder = args.dir or default_dir("fleet" if args.fleet is not None else cell)
    try:
        written = init(folder, cell, force=args.force, hosts=args.host, others=others)
    except FileExistsError as exc:
        print(f"sonrt secure init: {exc}", file=sys.stderr)
        return 2
    print(
        f"sonrt secure init: cell(s) {', '.join([cell, *others][:10])}: {len(written)} files in {folder} (owner only)"
    )
    print(f"  router:   sonrt router --config {folder / ROUTER_CONFIG}   (or: sonrt up --secure --secure-dir {folder})")
    print(f"  services: SONRT_ZENOH_CONFIG={client_config(folder, '<service>')}")
    print(f"  you:      SONRT_ZENOH_CONFIG={client_config(folder, OPERATOR)}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from sonrt_tools.runner import run_service

    return run_service(args.service)


def _cmd_schemas(args: argparse.Namespace) -> int:
    from schemas.export import export_json_schemas, stale_json_schemas

    if args.check:
        stale = stale_json_schemas()
        for name in stale:
            print(f"stale: schemas/json/{name}", file=sys.stderr)
        return 1 if stale else 0
    for path in export_json_schemas():
        print(f"wrote schemas/json/{path.name}")
    return 0


def _cmd_endpoints(args: argparse.Namespace) -> int:
    from schemas.endpoints import endpoints_table

    print(endpoints_table())
    return 0


def _cmd_settings(args: argparse.Namespace) -> int:
    from schemas.settings import settings_table, unknown_variables

    print(settings_table())
    unknown = unknown_variables()
    if unknown:
        print(f"\nunknown SONRT_ variables in this environment (ignored): {', '.join(unknown)}", file=sys.stderr)
    return 0


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return value


def _floats(text: str, count: int) -> tuple[float, ...]:
    values = tuple(float(v) for v in text.split(","))
    if len(values) != count:
        raise argparse.ArgumentTypeError(f"expected {count} comma-separated numbers, got {text!r}")
    return values


def _cmd_sim(args: argparse.Namespace) -> int:
    """The simulator's own interface (sim only): reset, truth, disturb, fault."""
    from schemas import sim
    from schemas.common import parse_shelf
    from sonrt.bus import RequestFailed, open_session, request
    from sonrt.config import cell_keys

    keys = cell_keys()
    try:
        if args.action == "reset":
            message = sim.SimReset(layout=parse_shelf(args.layout) if args.layout else None, seed=args.seed)
            key, reply_model = keys.sim_reset, sim.LayoutReply
        elif args.action == "truth":
            message, key, reply_model = sim.SimTruthRequest(), keys.sim_truth, sim.SimTruth
        elif args.action == "disturb":
            message = sim.SimDisturb(action=args.person, src=args.src, dst=args.dst, cls=args.cls)
            key, reply_model = keys.sim_disturb, sim.LayoutReply
        else:
            message = sim.SimFault(
                slip_next_grasp=True if args.slip_next_grasp else None,
                slip_when=args.slip_when,
                camera_mount_offset_xyz=args.camera_offset,
                camera_mount_offset_rpy=args.camera_rpy,
                camera_principal_offset_px=args.principal_offset,
                camera_focal_scale=args.focal_scale,
                depth_noise=args.depth_noise,
            )
            key, reply_model = keys.sim_fault, sim.FaultReply
    except ValueError as exc:
        print(f"sonrt sim {args.action}: {exc}", file=sys.stderr)
        return 2
    try:
        session = open_session(timeout_s=5.0)
    except ConnectionError as exc:
        print(f"sonrt sim: {exc}", file=sys.stderr)
        return 1
    try:
        print(request(session, key, message, reply_model, timeout_s=30.0).model_dump_json(indent=2))
        return 0
    except RequestFailed as exc:
        print(f"sonrt sim {args.action}: {exc}", file=sys.stderr)
        return 1
    finally:
        session.close()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sonrt", description="The sonrt shelf-sorting robot cell")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("up", help="start an embedded Zenoh router and the services (all by default)")
    p.add_argument("services", nargs="*", help="services to start")
    p.add_argument("--listen", default=ROUTER_ENDPOINT, help="the embedded router's endpoint (open: loopback only)")
    p.add_argument(
        "--secure",
        action="store_true",
        help="each service its own credentials, the router enforcing the cell's access control",
    )
    p.add_argument(
        "--secure-dir", type=Path, help="the credentials (made there if missing; default ~/.sonrt/secure/<cell>)"
    )
    fleet = p.add_mutually_exclusive_group()
    fleet.add_argument(
        "--cells",
        type=_positive,
        help="a fleet of N simulated cells cell1..cellN on the one router, sharing the sorter, motion and the recorder",
    )
    fleet.add_argument(
        "--fleet", type=Path, help="a fleet file (YAML: cells, each with its cell config and REST port; docs/fleet.md)"
    )
    p.add_argument(
        "--motion-pool",
        type=_positive,
        help="a fleet's motion services, each planning for every N-th cell (default: one per cell, at most one per core: planning is CPU-bound)",
    )
    p.set_defaults(func=_cmd_up)

    p = sub.add_parser("demo", help="the main job: start the cell, books at random, sort, print the result")
    p.add_argument("--seed", type=int, help="the random layout's seed (default: a new one, printed)")
    p.add_argument("--target", help="e.g. R,G,B,_,_,_ (default: the cell config's)")
    p.add_argument("--listen", default=ROUTER_ENDPOINT, help="the embedded router's endpoint")
    p.add_argument(
        "--verbose",
        action="store_true",
        help="every service's log and the launcher's lines here too (default: only warnings and errors; all in the log file)",
    )
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("secure", help="the bus's credentials and access control (docs/security.md)")
    secure = p.add_subparsers(dest="secure_command", required=True)
    p = secure.add_parser(
        "init",
        help="write a user and password per service and an operator, the router's config with access control, a client config each",
    )
    p.add_argument("--dir", type=Path, help="where (default ~/.sonrt/secure/<cell>)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--cell", help="the cell id (default SONRT_CELL)")
    which.add_argument(
        "--fleet",
        type=Path,
        help="a fleet file: the access control covers each of its cells (default dir ~/.sonrt/secure/fleet)",
    )
    p.add_argument(
        "--force", action="store_true", help="make new credentials where some exist (restart every process with them)"
    )
    p.add_argument(
        "--host",
        action="append",
        default=[],
        help="a name or address other hosts reach the router at, for its TLS certificate (repeatable)",
    )
    p.set_defaults(func=_cmd_secure_init)

    p = sub.add_parser("run", help="run one service in the foreground against SONRT_ZENOH_CONNECT")
    p.add_argument("service")
    p.set_defaults(func=_cmd_run)

    p = add_health_arguments(
        sub.add_parser("health", help="which roles are alive on the bus (exit 1 if a named one is not)")
    )
    p.set_defaults(func=run_health)

    p = sub.add_parser("sim", help="the simulator's own interface: reset, truth, disturb, fault (sim only)")
    sim_sub = p.add_subparsers(dest="action", required=True)
    q = sim_sub.add_parser("reset", help="arm to start pose, books to a layout")
    group = q.add_mutually_exclusive_group(required=True)
    group.add_argument("--layout", help="e.g. G,B,_,R,_,_")
    group.add_argument("--seed", type=int, help="a reproducible random layout")
    sim_sub.add_parser("truth", help="where every book really is")
    q = sim_sub.add_parser(
        "disturb", help="act at the shelf as a person would: move, take, return or knock over a book"
    )
    q.add_argument(
        "--person",
        choices=["move", "take", "return", "knock"],
        default="move",
        help="what the person does (default move)",
    )
    q.add_argument("--src", type=int, help="the slot of the book moved, taken or knocked over")
    q.add_argument("--dst", type=int, help="the slot a book is moved or returned to")
    q.add_argument("--cls", help="return: the class of the book put back (default: any book in no slot)")
    q = sim_sub.add_parser("fault", help="inject faults for tests and evaluation")
    q.add_argument("--slip-next-grasp", action="store_true")
    q.add_argument("--slip-when", choices=["transfer", "lift"], help="drop in transfer, or slip out at the lift")
    q.add_argument("--camera-offset", type=lambda t: _floats(t, 3), help="x,y,z of the real mount minus nominal [m]")
    q.add_argument("--camera-rpy", type=lambda t: _floats(t, 3), help="roll,pitch,yaw of the real mount [rad]")
    q.add_argument(
        "--principal-offset",
        type=lambda t: _floats(t, 2),
        help="du,dv of the real principal point from the configured [px]",
    )
    q.add_argument("--focal-scale", type=float, help="the real focal length over the configured one, e.g. 1.005")
    q.add_argument("--depth-noise", type=float, help="extra depth noise std at 1 m [m]")
    p.set_defaults(func=_cmd_sim)

    from sonrt_tools.commands.calibrate import add_calibrate_command, add_calibration_board_command
    from sonrt_tools.commands.camera import add_camera_command
    from sonrt_tools.commands.fleet import add_fleet_command
    from sonrt_tools.commands.plan import add_plan_command
    from sonrt_tools.commands.router import add_router_command
    from sonrt_tools.commands.sort import add_sort_command
    from sonrt_tools.commands.view import add_view_command
    from sonrt_tools.evaluation.cli_eval import add_eval_command

    add_plan_command(sub)
    add_router_command(sub)
    add_sort_command(sub)
    add_calibrate_command(sub)
    add_calibration_board_command(sub)
    add_camera_command(sub)
    add_view_command(sub)
    add_fleet_command(sub)
    add_eval_command(sub)

    p = sub.add_parser("endpoints", help="the bus interface: every key, its role, models, timeout and errors")
    p.set_defaults(func=_cmd_endpoints)
    p = sub.add_parser("settings", help="every setting (environment variable), its default and what it does")
    p.set_defaults(func=_cmd_settings)

    p = sub.add_parser("schemas", help="export every message's JSON Schema to schemas/json/")
    p.add_argument("--check", action="store_true", help="exit 1 if the exported files are stale")
    p.set_defaults(func=_cmd_schemas)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
