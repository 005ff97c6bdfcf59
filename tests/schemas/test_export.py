"""The exported JSON Schemas in schemas/json/ are current (`sonrt schemas` rewrites them)."""

from schemas.export import JSON_DIR, export_json_schemas, schema_models, stale_json_schemas


def test_exported_json_schemas_are_current():
    stale = stale_json_schemas()
    assert not stale, f"run `sonrt schemas`: stale files in schemas/json/: {stale}"


def test_staleness_is_detected(tmp_path):
    export_json_schemas(tmp_path)
    assert stale_json_schemas(tmp_path) == []
    victim = sorted(tmp_path.glob("*.json"))[0]
    victim.write_text("{}\n")
    (tmp_path / "gone.Model.json").write_text("{}\n")
    assert stale_json_schemas(tmp_path) == sorted([victim.name, "gone.Model.json"])


def test_every_message_module_is_exported():
    modules = {name.split(".")[0] for name in schema_models()}
    assert {"arm", "common", "config"} <= modules
    assert JSON_DIR.name == "json"
