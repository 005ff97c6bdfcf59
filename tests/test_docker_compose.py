"""docker-compose.yml, checked with a real compose parser (Debian's docker-compose; no engine needed)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from sonrt.runner import available_services

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker-compose.yml"


def compose_config(path: Path) -> subprocess.CompletedProcess:
    binary = shutil.which("docker-compose")
    assert binary, "docker-compose is missing: scripts/setup.sh installs it"
    return subprocess.run([binary, "-f", str(path), "config"], capture_output=True, text=True, timeout=60, cwd=ROOT)


@pytest.fixture(scope="module")
def resolved() -> dict:
    result = compose_config(COMPOSE)
    assert result.returncode == 0, result.stderr
    return yaml.safe_load(result.stdout)


def test_parser_rejects_an_unknown_option(tmp_path):
    broken = tmp_path / "docker-compose.yml"
    broken.write_text("services:\n  router:\n    image: eclipse/zenoh:1.10.2\n    no_such_option: 1\n")
    assert compose_config(broken).returncode != 0


def test_router_is_pinned_and_listens_on_7447(resolved):
    router = resolved["services"]["router"]
    image, _, tag = router["image"].partition(":")
    assert image == "eclipse/zenoh" and tag and tag != "latest"
    assert "tcp/[::]:7447" in router["command"]


def test_every_service_has_an_entry_that_runs_it(resolved):
    services = resolved["services"]
    for name in available_services():
        assert name in services, f"{name} has a service module but no compose entry"
        entry = services[name]
        assert entry["command"] == ["run", name]
        assert entry["environment"]["SONRT_ZENOH_CONNECT"] == "tcp/router:7447"
        assert entry["healthcheck"]["test"] == ["CMD", "sonrt", "health", name]
        assert "router" in entry["depends_on"]
    for name, entry in services.items():
        if name != "router":
            assert entry["command"][1] in available_services(), f"{name} runs a service that does not exist"


def test_image_entrypoint_is_the_sonrt_console_script():
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert 'ENTRYPOINT ["sonrt"]' in dockerfile
    assert "-c constraints.txt" in dockerfile
