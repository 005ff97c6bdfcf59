"""The REST API's bearer tokens: where they come from, and which role a presented one has.

Two roles: `operator` (everything: sort, cancel, calibrate) and `viewer` (reading: jobs, events,
recordings, the shelf). A token is `SONRT_API_TOKEN` / `SONRT_API_VIEWER_TOKEN`, or the content of the
file `SONRT_API_TOKEN_FILE` / `SONRT_API_VIEWER_TOKEN_FILE` names. With no operator token set, the
executive makes one on its first start in `~/.sonrt/api-token` (`SONRT_API_TOKEN_HOME`, mode 0600) and the command-line clients
on the same host read it there, so nothing has to be configured on one machine.
"""

from __future__ import annotations

import hmac
import os
import secrets
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from schemas.settings import ApiTokenSettings, variables

Role = Literal["operator", "viewer"]
TOKEN_BYTES = 32  # 256 bits, URL-safe base64: 43 characters


class CredentialError(RuntimeError):
    """A token setting that cannot be used (a file that is missing, unreadable or empty)."""


def _read(path: Path, what: str) -> str:
    try:
        token = path.read_text().strip()
    except OSError as exc:
        raise CredentialError(f"{what}: cannot read {path}: {exc.strerror}") from exc
    if not token:
        raise CredentialError(f"{what}: {path} is empty")
    return token


def _create(path: Path) -> str:
    """A new token in `path`, readable by its owner only; the one already there if another process
    made it first (two executives starting at once agree on one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(TOKEN_BYTES)
    # Written whole under a name of its own (mode 0600), then linked into place, which fails if the file is
    # there: another process sees no file or the whole token. Created empty and then written, a second
    # executive starting at once could read it empty and fail.
    fd, written = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as out:
            out.write(token + "\n")
        try:
            os.link(written, path)
        except FileExistsError:
            return _read(path, "the operator token")
    finally:
        os.unlink(written)
    return token


def operator_token(settings: ApiTokenSettings | None = None, create: bool = False) -> str | None:
    """The operator token: the variable, else the file it names, else the default file (made when
    `create`, as the executive does); None when there is none and `create` is off (a client)."""
    settings = settings or ApiTokenSettings()
    if settings.api_token is not None:
        return settings.api_token.get_secret_value()
    if settings.api_token_file is not None:
        return _read(settings.api_token_file, "SONRT_API_TOKEN_FILE")
    if settings.api_token_home.is_file():
        return _read(settings.api_token_home, "the operator token")
    return _create(settings.api_token_home) if create else None


def settings_in(environ: Mapping[str, str]) -> ApiTokenSettings:
    """The token settings a process started with `environ` reads (a cell this process started)."""
    given: dict[str, Any] = {  # the settings class parses each field's text, as it does its variable's
        field: environ[name]
        for name, (cls, field) in variables().items()
        if cls is ApiTokenSettings and name in environ
    }
    return ApiTokenSettings(**given)


def token_source(settings: ApiTokenSettings) -> str:
    """Where the operator token comes from, for a log line (never the token)."""
    if settings.api_token is not None:
        return "SONRT_API_TOKEN"
    if settings.api_token_file is not None:
        return str(settings.api_token_file)
    return str(settings.api_token_home)


def viewer_token(settings: ApiTokenSettings | None = None) -> str | None:
    settings = settings or ApiTokenSettings()
    if settings.api_viewer_token is not None:
        return settings.api_viewer_token.get_secret_value()
    if settings.api_viewer_token_file is not None:
        return _read(settings.api_viewer_token_file, "SONRT_API_VIEWER_TOKEN_FILE")
    return None


def client_token(settings: ApiTokenSettings | None = None) -> str | None:
    """What a client presents: the operator token if it has one, else the viewer's."""
    settings = settings or ApiTokenSettings()
    return operator_token(settings) or viewer_token(settings)


@dataclass(frozen=True, repr=False)  # repr off: a token must never reach a log line
class ApiTokens:
    operator: str
    viewer: str | None = None

    def role(self, presented: str | None) -> Role | None:
        """The role `presented` grants, compared in constant time (no timing tells how much of it was right)."""
        if not presented:
            return None
        given = presented.encode()
        if hmac.compare_digest(given, self.operator.encode()):
            return "operator"
        if self.viewer is not None and hmac.compare_digest(given, self.viewer.encode()):
            return "viewer"
        return None

    @classmethod
    def for_server(cls, settings: ApiTokenSettings | None = None) -> ApiTokens:
        settings = settings or ApiTokenSettings()
        operator = operator_token(settings, create=True)
        assert operator is not None  # created when missing
        viewer = viewer_token(settings)
        if viewer is not None and hmac.compare_digest(viewer.encode(), operator.encode()):
            raise CredentialError("the viewer token equals the operator token: a viewer would be an operator")
        return cls(operator, viewer)


def main(argv: list[str] | None = None) -> int:
    """`python -m sonrt.credentials --print-operator-token`: this host's operator token, made if missing
    (scripts/docker-up.sh hands it to the executive's container). It prints only on that explicit ask."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m sonrt.credentials", description=main.__doc__)
    parser.add_argument("--print-operator-token", action="store_true", required=True)
    parser.parse_args(argv)
    try:
        print(operator_token(create=True))
    except CredentialError as exc:
        print(f"sonrt.credentials: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
