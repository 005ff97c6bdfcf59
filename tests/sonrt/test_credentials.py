"""The API's tokens: where each comes from, the file the executive makes, and the role a token grants."""

from __future__ import annotations

import stat
import threading

import pytest

from schemas.settings import ApiTokenSettings
from sonrt.credentials import (
    ApiTokens,
    CredentialError,
    client_token,
    operator_token,
    settings_in,
    token_source,
    viewer_token,
)


def settings(tmp_path, **fields) -> ApiTokenSettings:
    return ApiTokenSettings(api_token_home=tmp_path / "home" / "api-token", **fields)


def test_the_executive_makes_an_owner_only_token_once_and_clients_read_it(tmp_path):
    given = settings(tmp_path)
    assert operator_token(given) is None  # a client finds none before the executive's first start
    made = operator_token(given, create=True)
    assert len(made) >= 43
    assert stat.S_IMODE(given.api_token_home.stat().st_mode) == 0o600
    assert operator_token(given, create=True) == made == operator_token(given) == client_token(given)
    assert token_source(given) == str(given.api_token_home)


def test_two_executives_starting_at_once_agree_on_one_token(tmp_path):
    given, made = settings(tmp_path), []
    threads = [threading.Thread(target=lambda: made.append(operator_token(given, create=True))) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(made) == 8, "an executive failed to read the token another was writing"
    assert len(set(made)) == 1 and made[0] == given.api_token_home.read_text().strip()


def test_a_variable_comes_before_a_file_and_a_file_before_the_home(tmp_path):
    token_file = tmp_path / "operator"
    token_file.write_text("token-from-a-file-0123\n")
    assert operator_token(settings(tmp_path, api_token_file=token_file), create=True) == "token-from-a-file-0123"
    assert (
        operator_token(settings(tmp_path, api_token="token-from-the-variable", api_token_file=token_file))
        == "token-from-the-variable"
    )
    assert not (tmp_path / "home" / "api-token").exists()  # none made where one was given
    environ = {"SONRT_API_TOKEN_FILE": str(token_file), "SONRT_API_VIEWER_TOKEN": "viewer-token-0123456"}
    assert operator_token(settings_in(environ)) == "token-from-a-file-0123"
    assert viewer_token(settings_in(environ)) == "viewer-token-0123456"


@pytest.mark.parametrize("content", [None, ""])
def test_a_token_file_that_is_missing_or_empty_is_a_clear_error(tmp_path, content):
    token_file = tmp_path / "operator"
    if content is not None:
        token_file.write_text(content)
    with pytest.raises(CredentialError, match="SONRT_API_TOKEN_FILE"):
        operator_token(settings(tmp_path, api_token_file=token_file), create=True)


def test_a_short_token_is_refused_by_the_settings(tmp_path):
    with pytest.raises(ValueError, match="at least 16"):
        settings(tmp_path, api_token="short")


def test_roles_and_what_never_grants_one(tmp_path):
    tokens = ApiTokens(operator="operator-token-0123", viewer="viewer-token-01234")
    assert tokens.role("operator-token-0123") == "operator"
    assert tokens.role("viewer-token-01234") == "viewer"
    for wrong in (None, "", "operator-token-012", "operator-token-01234", "OPERATOR-TOKEN-0123"):
        assert tokens.role(wrong) is None
    assert "0123" not in repr(tokens)  # a token never reaches a log line by a repr
    with pytest.raises(CredentialError, match="viewer token equals the operator token"):
        ApiTokens.for_server(settings(tmp_path, api_token="same-token-0123456", api_viewer_token="same-token-0123456"))
