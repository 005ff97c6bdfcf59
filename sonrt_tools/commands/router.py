"""`sonrt router`: the cell's Zenoh router as a process of its own, the same router-mode session that
`sonrt up` embeds. Containers run it (the compose `router` service), and so can a host that runs the
services apart. It needs nothing but the bus settings; `eclipse/zenoh`'s zenohd does the same job where
that image can be pulled.
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from schemas.settings import ROUTER_ENDPOINT
from sonrt.bus import open_session
from sonrt_tools.signals import stop_on_signals


def run_router(args: argparse.Namespace) -> int:
    stop = threading.Event()
    stop_on_signals(stop)
    listen = args.listen or [ROUTER_ENDPOINT]
    try:
        session = open_session("router", listen=listen, config_file=args.config)
    except (ConnectionError, ValueError) as exc:  # a busy port; a config file that is missing or invalid
        print(f"sonrt router: {exc}", file=sys.stderr)
        return 1
    try:
        print(
            f"sonrt router: listening on {', '.join(listen)} (zid {session.zid()}); Ctrl-C or SIGTERM stops it",
            flush=True,
        )
        stop.wait()
        return 0
    finally:
        session.close()


def add_router_command(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "router", help="the cell's Zenoh router (the one `sonrt up` embeds), until Ctrl-C or SIGTERM"
    )
    p.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"an endpoint to listen on, repeatable (default {ROUTER_ENDPOINT}: this host only)",
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="a Zenoh JSON5 config file to start from (default: SONRT_ZENOH_CONFIG); mode, listen endpoints and scouting are set on top",
    )
    p.set_defaults(func=run_router)
    return p
