"""Export the JSON Schema of every message and config model to `schemas/json/` (`sonrt schemas`)."""

from __future__ import annotations

import importlib
import inspect
import json
import pkgutil
from pathlib import Path

import pydantic

import schemas

JSON_DIR = Path(schemas.__file__).parent / "json"
_SKIP_MODULES = {"export", "keys"}


def schema_models() -> dict[str, type[pydantic.BaseModel]]:
    """`<module>.<Model>` -> model, for every pydantic model defined in a schemas module."""
    models: dict[str, type[pydantic.BaseModel]] = {}
    for info in pkgutil.iter_modules(schemas.__path__):
        if info.name in _SKIP_MODULES:
            continue
        module = importlib.import_module(f"schemas.{info.name}")
        for name, obj in vars(module).items():
            if (
                inspect.isclass(obj)
                and issubclass(obj, pydantic.BaseModel)
                and obj.__module__ == module.__name__
                and not name.startswith("_")
                and obj.model_fields  # bases such as Message carry no fields of their own
            ):
                models[f"{info.name}.{name}"] = obj
    return dict(sorted(models.items()))


def render(model: type[pydantic.BaseModel]) -> str:
    return json.dumps(model.model_json_schema(), indent=2, sort_keys=True) + "\n"


def expected_files() -> dict[str, str]:
    return {f"{name}.json": render(model) for name, model in schema_models().items()}


def export_json_schemas(directory: Path = JSON_DIR) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    wanted = expected_files()
    for old in directory.glob("*.json"):
        if old.name not in wanted:
            old.unlink()
    paths = []
    for filename, text in wanted.items():
        path = directory / filename
        path.write_text(text)
        paths.append(path)
    return paths


def stale_json_schemas(directory: Path = JSON_DIR) -> list[str]:
    """Files that are missing, differ from the models, or belong to no model."""
    wanted = expected_files()
    present = {p.name: p.read_text() for p in directory.glob("*.json")} if directory.is_dir() else {}
    stale = [name for name, text in wanted.items() if present.get(name) != text]
    stale += [name for name in present if name not in wanted]
    return sorted(stale)
