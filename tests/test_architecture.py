"""The layering holds (import-linter's contracts in pyproject.toml): services import only the runtime
library and the schemas, never each other; the library imports no service; the schemas import nothing
of ours; the operator's tools (`sonrt_tools`) and the sim-only tooling (`lab`) sit above them all. And no module or function grows past its
length unnoticed."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_import_contracts_are_kept():
    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "2 kept, 0 broken" in done.stdout


# Rooms with one concern each (issue 26): no module over MAX_MODULE_LINES lines, no function over
# MAX_FUNCTION_LINES (its `def` line to its last, nested functions counted in it and on their own), in the
# code the cell runs. What is over today is listed with its reason; a new one fails, and so does a listed
# one that got fixed (take it off the list: the list only shrinks).
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60
SIZED = ("schemas", "sonrt", "sonrt_tools", "services", "lab")
TOO_LONG = {
    "schemas/settings.py": "every service's settings in one module, each class small; one module per service's settings is next",
    "sonrt_tools/cli.py::build_parser": "every subcommand's arguments in one argparse tree; one function per subcommand is next",
    "sonrt_tools/evaluation/report.py::report_markdown": "the report's sections in order in one function; one function per section is next",
    "sonrt_tools/evaluation/campaign.py": "the campaign's runs, summary and storage together; the summary to a module of its own is next",
    "sonrt_tools/evaluation/trials.py": "the trial's setup, run and scoring together; the scoring to a module of its own is next",
    "sonrt_tools/evaluation/trials.py::run_trial": "one trial start to end (launch, inject, sort, score); its steps to functions is next",
    "services/executive/api.py::create_app": "FastAPI routes declared in one factory; splitting into routers is next",
    "services/fleet/api.py::create_app": "FastAPI routes declared in one factory; splitting into routers is next",
    "services/sim_arm/simulator.py::Simulator.__init__": "the MuJoCo model's joint, actuator, geom and book ids looked up once; grouping them per part is next",
    "services/sim_arm/service.py::setup": "the arm service's queryables and watchdog wired in one setup; one function per queryable is next",
    "services/perception/slots.py::assign_slots": "one assignment pass over a row's detections; its checks to functions is next",
    "services/perception/service.py::setup": "the perception service's queryables wired in one setup; one function per queryable is next",
    "services/motion/primitives.py": "every primitive's planning in one module; one module per primitive is next",
    "services/motion/primitives.py::Planner.place": "the place's scenes and segments (carry, insert, set down, release, retreat) in order in one method",
}


def _too_long() -> dict[str, int]:
    """Each module and function over its limit, by `path` or `path::Class.function`: its lines."""
    found: dict[str, int] = {}
    for top in SIZED:
        for path in sorted((ROOT / top).rglob("*.py")):
            name = path.relative_to(ROOT).as_posix()
            text = path.read_text()
            if len(text.splitlines()) > MAX_MODULE_LINES:
                found[name] = len(text.splitlines())
            found.update(_long_functions(ast.parse(text), f"{name}::"))
    return found


def _long_functions(node: ast.AST, prefix: str) -> dict[str, int]:
    found: dict[str, int] = {}
    for child in ast.iter_child_nodes(node):
        inner = prefix
        if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
            lines = child.end_lineno - child.lineno + 1 if child.end_lineno is not None else 0
            if lines > MAX_FUNCTION_LINES:
                found[prefix + child.name] = lines
            inner = f"{prefix}{child.name}."
        elif isinstance(child, ast.ClassDef):
            inner = f"{prefix}{child.name}."
        found.update(_long_functions(child, inner))
    return found


def test_no_module_or_function_is_over_its_length_but_the_listed_ones():
    found = _too_long()
    new = {name: lines for name, lines in found.items() if name not in TOO_LONG}
    fixed = sorted(set(TOO_LONG) - set(found))
    assert not new, f"over {MAX_MODULE_LINES} lines a module or {MAX_FUNCTION_LINES} a function: {new}"
    assert not fixed, f"no longer over its limit: take it off TOO_LONG: {fixed}"


def test_building_the_cli_imports_no_campaign_or_plotting_library():
    """Every `sonrt` process builds the whole parser, each service's `sonrt run` included: what one command
    needs to run (scipy for a campaign's intervals, matplotlib for its plots) is imported when it runs."""
    probe = (
        "import sys; from sonrt_tools.cli import build_parser; build_parser(); "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'matplotlib', 'mujoco', 'rerun', 'cv2'}))"
    )
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "[]"
