"""Tokens: generated once and kept 0600 in data_dir, config tokens win, roles resolve."""

import json
import stat

import pytest

from lumenforce.service.auth import AuthConfigError, Role, Tokens, bearer_token
from lumenforce.service.config import AuthConfig


def test_generated_tokens_are_kept_private_and_stable(tmp_path):
    tokens = Tokens.load(AuthConfig(), tmp_path)
    path = tmp_path / "tokens.json"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    stored = json.loads(path.read_text())
    assert set(stored) == {"viewer", "operator", "researcher"}
    assert len({*stored.values()}) == 3 and all(len(t) >= 24 for t in stored.values())
    again = Tokens.load(AuthConfig(), tmp_path)
    for role in Role:
        assert again.token(role) == tokens.token(role) == stored[role.value]
        assert again.role_of(stored[role.value]) is role


def test_config_tokens_win_and_are_not_written(tmp_path):
    auth = AuthConfig(operator_token="o" * 20)
    tokens = Tokens.load(auth, tmp_path)
    assert tokens.role_of("o" * 20) is Role.operator
    assert "operator" not in json.loads((tmp_path / "tokens.json").read_text())
    assert tokens.role_of("o" * 19) is None and tokens.role_of("") is None
    assert tokens.role_of(None) is None


@pytest.mark.parametrize(("auth", "match"), [
    (AuthConfig(viewer_token="short"), "at least 16"),
    (AuthConfig(viewer_token="x" * 16, operator_token="x" * 16), "same token")])
def test_bad_tokens_name_the_problem(tmp_path, auth, match):
    with pytest.raises(AuthConfigError, match=match):
        Tokens.load(auth, tmp_path)


def test_unreadable_tokens_file(tmp_path):
    (tmp_path / "tokens.json").write_text("{not json")
    with pytest.raises(AuthConfigError, match="tokens.json"):
        Tokens.load(AuthConfig(), tmp_path)


@pytest.mark.parametrize(("header", "token"), [
    ("Bearer abc", "abc"), ("bearer  abc ", "abc"), ("Basic abc", None), ("Bearer", None),
    (None, None), ("", None)])
def test_bearer_header(header, token):
    assert bearer_token(header) == token
