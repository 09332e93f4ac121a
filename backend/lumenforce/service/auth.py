"""Bearer-token roles of the service: viewer (dashboard), operator (robot and trials),
researcher (downloads and reports); operator and researcher can view too.

Tokens come from RIG.toml [auth]; a role left empty gets a generated one
(`secrets.token_urlsafe`) at first start, kept in data_dir/tokens.json (mode 0600) so it stays
the same across restarts. No token: 401; a token without the needed role: 403.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Mapping
from enum import StrEnum
from pathlib import Path

from lumenforce.errors import LumenForceError
from lumenforce.service.config import AuthConfig

TOKENS_FILE = "tokens.json"
MIN_TOKEN_CHARS = 16


class Role(StrEnum):
    viewer = "viewer"
    operator = "operator"
    researcher = "researcher"


# what each permission needs: "view" any role, "operate" the operator, "research" the researcher
VIEW = frozenset(Role)
OPERATE = frozenset({Role.operator})
RESEARCH = frozenset({Role.researcher})


class AuthConfigError(LumenForceError, ValueError):
    """Unusable tokens (too short, shared by two roles, unreadable tokens.json)."""


class Tokens:
    """The token of each role; `role_of(token)` compares in constant time."""

    def __init__(self, tokens: Mapping[Role, str]) -> None:
        missing = [r.value for r in Role if not tokens.get(r)]
        if missing:
            raise AuthConfigError(f"no token for role(s) {', '.join(missing)}")
        for role, token in tokens.items():
            if len(token) < MIN_TOKEN_CHARS:
                raise AuthConfigError(f"auth.{role.value}_token: must have at least "
                                      f"{MIN_TOKEN_CHARS} characters, got {len(token)}")
        values = list(tokens.values())
        if len(set(values)) != len(values):
            raise AuthConfigError("auth: two roles have the same token; give each its own")
        self._tokens = dict(tokens)

    def token(self, role: Role) -> str:
        return self._tokens[role]

    def role_of(self, token: str | None) -> Role | None:
        """The role of a presented token, None if it is no known token."""
        if not token:
            return None
        found: Role | None = None
        for role, known in self._tokens.items():
            if secrets.compare_digest(known.encode(), token.encode()):
                found = role
        return found

    @classmethod
    def load(cls, auth: AuthConfig, data_dir: Path) -> Tokens:
        """Tokens of [auth], the empty ones taken from data_dir/tokens.json or generated and
        written there (0600)."""
        given = {role: str(getattr(auth, f"{role.value}_token") or "") for role in Role}
        path = data_dir / TOKENS_FILE
        stored: dict[str, str] = {}
        if path.exists():
            try:
                raw = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise AuthConfigError(f"{path}: unreadable ({exc}); fix or delete it "
                                      "to generate new tokens") from None
            if not isinstance(raw, dict) or not all(
                    isinstance(v, str) for v in raw.values()):
                raise AuthConfigError(f"{path}: must be a JSON object of role: token strings")
            stored = raw
        tokens: dict[Role, str] = {}
        changed = False
        for role in Role:
            if given[role]:
                tokens[role] = given[role]
            elif stored.get(role.value):
                tokens[role] = stored[role.value]
            else:
                tokens[role] = secrets.token_urlsafe(24)
                changed = True
        result = cls(tokens)
        if changed:
            _write_private(path, {r.value: t for r, t in tokens.items() if not given[r]})
        return result


def _write_private(path: Path, data: dict[str, str]) -> None:
    """Write JSON readable by the owner only (created 0600, then renamed into place)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2)
        fh.write("\n")
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)


def bearer_token(authorization: str | None) -> str | None:
    """The token of an `Authorization: Bearer <token>` header, None when absent/other."""
    if not authorization:
        return None
    scheme, _, token = authorization.strip().partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        return None
    return token.strip()
