"""`sonrt plan --current G,B,_,R,_,_ --target R,G,B,_,_,_`: the sorter's minimal-move planner offline (no cell)."""

from __future__ import annotations

import argparse
import sys

from schemas.common import parse_shelf
from schemas.sorter import PlanRequest
from services.sorter.planner import plan


def _cmd_plan(args: argparse.Namespace) -> int:
    try:
        request = PlanRequest(
            current=parse_shelf(args.current), target=parse_shelf(args.target), strategy=args.strategy
        )
    except ValueError as exc:
        print(f"sonrt plan: {exc}", file=sys.stderr)
        return 2
    try:
        reply = plan(request)
    except ValueError as exc:  # a shelf that is not the cell config's size
        print(f"sonrt plan: {exc}", file=sys.stderr)
        return 2
    print(reply.model_dump_json(indent=2))
    return 0


def add_plan_command(subparsers) -> None:
    p = subparsers.add_parser("plan", help="plan the fewest moves offline and print the reply JSON")
    p.add_argument("--current", required=True, help="e.g. G,B,_,R,_,_ (_ empty)")
    p.add_argument("--target", required=True, help="e.g. R,G,B,_,_,_ (_ empty, * don't care)")
    p.add_argument("--strategy", default="optimal", choices=["optimal", "paper"])
    p.set_defaults(func=_cmd_plan)
