"""docker-compose.yml and the Dockerfile, checked with a real compose parser (Debian's docker-compose;
no engine needed, so the stack itself is not started here)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from services.executive.zenoh_cell import DEPENDENCIES
from sonrt.cli import build_parser
from sonrt.runner import available_services

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker-compose.yml"
DOCKERFILE = (ROOT / "Dockerfile").read_text()


def compose_config(path: Path) -> subprocess.CompletedProcess:
    binary = shutil.which("docker-compose")
    assert binary, "docker-compose is missing: scripts/setup.sh installs it"
    return subprocess.run([binary, "-f", str(path), "config"], capture_output=True, text=True, timeout=60, cwd=ROOT)


@pytest.fixture(scope="module")
def resolved() -> dict:
    result = compose_config(COMPOSE)
    assert result.returncode == 0, result.stderr
    return yaml.safe_load(result.stdout)


@pytest.fixture(scope="module")
def services(resolved) -> dict:
    return resolved["services"]


def sonrt_command_exists(argv: list[str]) -> bool:
    """The sonrt CLI accepts these arguments (argparse exits on an unknown command)."""
    try:
        build_parser().parse_args(argv)
    except SystemExit:
        return False
    return True


def test_parser_rejects_an_unknown_option(tmp_path):
    broken = tmp_path / "docker-compose.yml"
    broken.write_text("services:\n  router:\n    image: eclipse/zenoh:1.10.2\n    no_such_option: 1\n")
    assert compose_config(broken).returncode != 0


def test_router_is_pinned_and_listens_on_7447(services):
    router = services["router"]
    image, _, tag = router["image"].partition(":")
    assert image == "eclipse/zenoh" and tag and tag != "latest"
    assert "tcp/[::]:7447" in router["command"]
    assert {"published": 7447, "target": 7447} in [{k: p[k] for k in ("published", "target")} for p in router["ports"]]


def test_every_service_has_an_entry_that_runs_it_against_the_router(services):
    for name in available_services():
        assert name in services, f"{name} has a service module but no compose entry"
        entry = services[name]
        assert entry["command"] == ["run", name]
        assert entry["environment"]["SONRT_ZENOH_CONNECT"] == "tcp/router:7447"
        assert "router" in entry["depends_on"]
        assert entry["image"] == services["sim_arm"]["image"] and entry["build"]["context"] == str(ROOT)


def test_every_entry_runs_a_service_that_exists(services):
    for name, entry in services.items():
        if name == "router":
            continue
        assert sonrt_command_exists(entry["command"]), f"{name}: sonrt {' '.join(entry['command'])} is no command"
        assert entry["command"][1] in available_services(), f"{name} runs a service that does not exist"


def test_healthchecks_use_liveliness_or_the_executive_health_endpoint(services):
    for name in available_services():
        test = services[name]["healthcheck"]["test"]
        if name == "executive":
            assert test[:3] == ["CMD", "python", "-c"] and "http://127.0.0.1:8080/health" in test[3]
            compile(test[3], "healthcheck", "exec")  # the check is valid Python
        else:
            assert test == ["CMD", "sonrt", "health", name]
            assert sonrt_command_exists(test[1:][1:])


def test_depends_on_waits_for_healthy_services_without_cycles(services):
    for name, entry in services.items():
        for needed, condition in entry.get("depends_on", {}).items():
            assert needed in services, f"{name} depends on {needed}, which has no entry"
            if condition["condition"] == "service_healthy":
                assert "healthcheck" in services[needed], f"{name} waits for {needed} to be healthy; it has no check"
    executive = services["executive"]["depends_on"]
    for dependency in DEPENDENCIES:
        assert executive[dependency] == {"condition": "service_healthy"}
    needing_recorder = [name for name, entry in services.items() if "recorder" in entry.get("depends_on", {})]
    assert needing_recorder == [], "nothing may wait for the recorder"

    def reaches(start: str, seen: tuple[str, ...] = ()) -> None:
        assert start not in seen, f"depends_on cycle: {' -> '.join((*seen, start))}"
        for needed in services[start].get("depends_on", {}):
            reaches(needed, (*seen, start))

    for name in services:
        reaches(name)


def test_the_executive_api_is_published_on_8080(services):
    executive = services["executive"]
    assert executive["environment"]["SONRT_API_HOST"] == "0.0.0.0"
    assert executive["environment"]["SONRT_API_PORT"] == "8080"
    assert any(p["published"] == 8080 and p["target"] == 8080 for p in executive["ports"])


def test_recordings_are_a_volume_the_recorder_writes_and_the_executive_reads(resolved, services):
    def mounts(entry) -> dict[str, tuple[str, str]]:
        found = {}
        for volume in entry.get("volumes", []):
            source, target, *mode = volume.split(":")
            found[target] = (source, mode[0] if mode else "rw")
        return found

    recorder, executive = services["recorder"], services["executive"]
    directory = recorder["environment"]["SONRT_RECORDINGS_DIR"]
    assert executive["environment"]["SONRT_RECORDINGS_DIR"] == directory
    volume, mode = mounts(recorder)[directory]
    assert mode == "rw" and volume in resolved["volumes"]
    assert mounts(executive)[directory] == (volume, "ro")
    assert "SONRT_RERUN_CONNECT" in recorder["environment"]


def test_image_installs_the_egl_libraries_and_runs_the_sonrt_console_script():
    assert 'ENTRYPOINT ["sonrt"]' in DOCKERFILE
    assert "-c constraints.txt" in DOCKERFILE
    assert re.search(r"^FROM python:3\.11-slim-\w+$", DOCKERFILE, re.M)
    for package in ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libopengl0"):
        assert package in DOCKERFILE, package
    assert "MUJOCO_GL=egl" in DOCKERFILE


def test_image_copies_paths_that_exist_and_the_build_context_leaves_out_local_state():
    for line in DOCKERFILE.splitlines():
        if line.startswith("COPY "):
            for source in line.split()[1:-1]:
                assert (ROOT / source).exists(), f"Dockerfile copies {source}, which does not exist"
    ignored = (ROOT / ".dockerignore").read_text().split()
    for path in (".venv", ".git", "recordings", "*.rrd"):
        assert path in ignored, path
