"""The compose stack as a user runs it, for the tests: the engine check, the image build (started in the
background as soon as the tests that need it are collected, so it overlaps the rest of the suite), and
`Stack`, which drives one compose project through the project's own scripts and the compose tool.

Figures measured along the way (build time, recovery times) are kept in FIGURES; the suite prints them
at its end (tests/conftest.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from tests.figures import FIGURES

ROOT = Path(__file__).resolve().parents[1]
BUILD_TIMEOUT_S = 1500.0  # from nothing: debootstrap, the wheels, the image (about 7 min here)


def compose_command() -> list[str] | None:
    """`docker compose` (v2) where it exists, else Debian's `docker-compose` (v1): scripts/docker-up.sh
    makes the same choice."""
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    binary = shutil.which("docker-compose")
    return [binary] if binary else None


def engine_problem() -> str | None:
    """Why the Docker tests cannot run here, or None."""
    if not shutil.which("docker"):
        return "no docker command on this machine"
    info = subprocess.run(
        ["docker", "info", "--format", "{{.ServerVersion}}"], capture_output=True, text=True, timeout=60
    )
    if info.returncode != 0:
        return f"no Docker engine answers: {(info.stderr or info.stdout).strip()[:300]}"
    if compose_command() is None:
        return "no compose tool (docker compose or docker-compose)"
    return None


class ImageBuild:
    """scripts/docker-build.sh as a low-priority background process, its output in a log file."""

    def __init__(self) -> None:
        self.log = Path(tempfile.mkdtemp(prefix="sonrt-docker-build-")) / "build.log"
        self.started = time.monotonic()
        with self.log.open("w") as out:
            self.process = subprocess.Popen(
                # low priority: beside the rest of the suite, it takes only the CPU the tests leave idle
                # (at equal priority the two slowed each other into more than their sum)
                [str(ROOT / "scripts" / "docker-build.sh"), "--low-priority"],
                cwd=ROOT,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )

    def wait(self) -> None:
        """Block until the build ends; raise with its last lines if it failed."""
        try:
            code = self.process.wait(timeout=max(1.0, BUILD_TIMEOUT_S - (time.monotonic() - self.started)))
        except subprocess.TimeoutExpired:
            self.process.kill()
            raise RuntimeError(f"the image build took over {BUILD_TIMEOUT_S:g} s; log: {self.log}") from None
        lines = self.log.read_text().splitlines()
        if code != 0:
            raise RuntimeError(f"scripts/docker-build.sh exited {code}; its last lines:\n" + "\n".join(lines[-30:]))
        for line in lines:
            if line.startswith(("docker-base: built", "docker-build: built")):
                FIGURES[line.split(":")[0]] = line.split(": ", 1)[1]


_build: ImageBuild | None = None


def start_image_build() -> None:
    """Start the build once (the suite's collection calls it when Docker tests are selected)."""
    global _build
    if _build is None and engine_problem() is None:
        _build = ImageBuild()


def built_image() -> None:
    """The image, built from this checkout (waits for the background build, or runs it now)."""
    start_image_build()
    assert _build is not None
    _build.wait()


class Stack:
    """One compose project of the cell on its own host ports, started and stopped as a user would."""

    def __init__(
        self, project: str, api_port: int, router_port: int, secure_dir: Path, env: dict[str, str] | None = None
    ):
        """`secure_dir`: the bus's credentials (scripts/docker-up.sh makes them there); this process is
        the cell's operator with them."""
        self.project = project
        self.secure_dir = secure_dir
        self.api = f"http://127.0.0.1:{api_port}"
        self.endpoint = f"tls/127.0.0.1:{router_port}"  # the router's certificate names 127.0.0.1
        self.env = {
            **os.environ,
            "COMPOSE_PROJECT_NAME": project,
            "SONRT_API_PORT": str(api_port),
            "SONRT_ROUTER_PORT": str(router_port),
            "SONRT_SECURE_DIR": str(secure_dir),
            **(env or {}),
        }
        self.network = f"{project}_default"

    @property
    def operator_config(self) -> Path:
        return self.secure_dir / "operator.json5"

    def compose(self, *args: str, timeout_s: float = 180.0) -> subprocess.CompletedProcess:
        result = subprocess.run(
            [*compose_command(), *args], cwd=ROOT, env=self.env, capture_output=True, text=True, timeout=timeout_s
        )
        if result.returncode != 0:
            raise RuntimeError(f"compose {' '.join(args)} exited {result.returncode}: {result.stderr[-2000:]}")
        return result

    def up(self) -> float:
        """scripts/docker-up.sh (the image is built already): every container healthy. Returns seconds."""
        started = time.monotonic()
        result = subprocess.run(
            [str(ROOT / "scripts" / "docker-up.sh"), "--no-build"],
            cwd=ROOT,
            env=self.env,
            capture_output=True,
            text=True,
            timeout=400,
        )
        if result.returncode != 0:
            raise RuntimeError(
                f"scripts/docker-up.sh exited {result.returncode}:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
            )
        return time.monotonic() - started

    def down(self, volumes: bool = False) -> None:
        self.compose("down", *(["--volumes"] if volumes else []), "--remove-orphans", timeout_s=240)

    def container(self, service: str) -> str:
        return self.compose("ps", "-q", service).stdout.strip()

    def logs(self, service: str) -> str:
        return self.compose("logs", "--no-color", service).stdout

    def docker(self, *args: str, timeout_s: float = 60.0) -> None:
        subprocess.run(["docker", *args], check=True, capture_output=True, timeout=timeout_s)
