# The checks tests/test_lint.py and tests/test_architecture.py make, before each commit:
#   .venv/bin/pre-commit install                      (once)
#   .venv/bin/pre-commit run --all-files              (by hand)
# Local hooks only, with the tools from the venv (`pip install -c constraints.txt -e '.[test]'`): no hook
# repository is fetched, so this works offline and runs the versions constraints.txt pins. The hooks find
# the tools on PATH: commit with the venv active, or PATH=.venv/bin:$PATH.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (the modules [tool.mypy] lists)
        entry: mypy
        language: system
        types_or: [python, pyi]
        pass_filenames: false  # the files pyproject.toml lists, not the changed ones: a change can break a caller
      - id: import-linter
        name: import-linter (the layering)
        entry: lint-imports
        language: system
        types: [python]
        pass_filenames: false
