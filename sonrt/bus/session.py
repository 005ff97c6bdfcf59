"""Opening a Zenoh session: its config (explicit endpoints, a base config file, the link lease) and the
client's retry while its router is still starting."""

from __future__ import annotations

import json
import time
from pathlib import Path

import zenoh

from schemas.settings import BusSettings

CLIENT_OPEN_TIMEOUT_S = 15.0


def session_config(
    mode: str,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    base: Path | None = None,
    lease_ms: int | None = None,
) -> zenoh.Config:
    """Explicit endpoints, multicast scouting off: tests, local processes and containers behave alike.
    `base`: a Zenoh config file to start from (for what the cell does not set: TLS, authentication).
    `lease_ms`: how soon a silent link (a cable pulled, a container cut off) is dropped, so that the
    liveliness tokens behind it go and the arm's watchdog and the executive's pause act on it."""
    config = zenoh.Config.from_file(str(base)) if base is not None else zenoh.Config()
    if base is not None:
        for key in RELATIVE_PATHS:
            _resolve_next_to(config, Path(base).parent, key)
    config.insert_json5("mode", json.dumps(mode))
    if lease_ms is not None:
        config.insert_json5("transport/link/tx/lease", json.dumps(lease_ms))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


# The file paths a config file may give relative to itself (sonrt_tools.secure writes them so).
RELATIVE_PATHS = (
    "transport/auth/usrpwd/dictionary_file",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
)


def _resolve_next_to(config: zenoh.Config, folder: Path, key: str) -> None:
    """A relative file path in a config file is relative to that file's folder (Zenoh would take it
    relative to the working directory): the folder can then be mounted anywhere."""
    value = json.loads(config.get_json(key))
    if isinstance(value, str) and value and not Path(value).is_absolute():
        config.insert_json5(key, json.dumps(str(folder / value)))


def open_session(
    mode: str = "client",
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    timeout_s: float = CLIENT_OPEN_TIMEOUT_S,
    config_file: Path | None = None,
) -> zenoh.Session:
    """Open a session (endpoints and config file from `BusSettings`, unless given); a client retries
    while its router is still starting."""
    settings = BusSettings()
    if mode == "client" and connect is None:
        connect = settings.zenoh_connect
    base = config_file if config_file is not None else settings.zenoh_config
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(session_config(mode, connect, listen, base, settings.zenoh_lease_ms))
        except zenoh.ZError as exc:
            if mode != "client" or time.monotonic() > deadline:
                raise ConnectionError(f"cannot open a zenoh {mode} session on {connect or listen}: {exc}") from exc
            time.sleep(0.2)  # the router is not up yet: poll until the deadline
