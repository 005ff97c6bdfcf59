"""The tree stays clean: ruff's lint rules and its format, and mypy on the modules pyproject.toml's
[tool.mypy] lists (the schemas and the runtime library). Each tool runs from this venv, from the repo
root, as `pre-commit` and a developer run it; a failure shows what the tool said."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


@pytest.mark.parametrize(
    "command",
    [["ruff", "check", "."], ["ruff", "format", "--check", "."], ["mypy"]],
    ids=["ruff-check", "ruff-format", "mypy"],
)
def test_the_tree_is_clean(command: list[str]):
    done = subprocess.run([str(BIN / command[0]), *command[1:]], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"`{' '.join(command)}` failed:\n{done.stdout[-6000:]}{done.stderr[-2000:]}"
