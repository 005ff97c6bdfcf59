"""`sonrt health [ROLE ...]`: which roles (schemas/endpoints.py: arm, camera, perception, ...) are alive on
the bus, by their processes' liveliness tokens; exit 1 if a named one is not.

Also runnable as `python -m sonrt_tools.health`, which imports only the bus: the compose healthchecks run it
every few seconds in every container, and the full CLI takes seconds to import its commands (plots,
kinematics) on a loaded machine, past a healthcheck's timeout."""

from __future__ import annotations

import argparse
import sys


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("roles", nargs="*", help="roles that must be alive (default: list those that are)")
    p.add_argument("--timeout", type=float, default=3.0)
    return p


def run_health(args: argparse.Namespace) -> int:
    """Exit 0 when every named role's liveliness token is on the bus (with none named: when the router
    answers)."""
    from sonrt.bus import alive_services, open_session
    from sonrt.config import cell_keys

    try:
        session = open_session(timeout_s=args.timeout)
    except ConnectionError as exc:
        print(f"sonrt health: {exc}", file=sys.stderr)
        return 1
    try:
        alive = alive_services(session, cell_keys(), timeout_s=args.timeout)
    finally:
        session.close()
    wanted = args.roles or sorted(alive)
    for name in wanted:
        print(f"{name:<11} {'alive' if name in alive else 'MISSING'}")
    return 0 if all(name in alive for name in wanted) else 1


if __name__ == "__main__":
    sys.exit(run_health(add_arguments(argparse.ArgumentParser(prog="sonrt health")).parse_args()))
