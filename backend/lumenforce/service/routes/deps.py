"""Shared route dependencies: the Runtime of the app and the role checks."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from lumenforce.service.auth import OPERATE, RESEARCH, VIEW, Role
from lumenforce.service.runtime import Runtime

_bearer = HTTPBearer(auto_error=False, description="the token of a role (see tokens.json)")


async def get_runtime(request: Request) -> Runtime:
    """The Runtime the app was made with (async, like the role check: the dependencies of
    the safety routes must not need a worker thread, which a stuck route could have taken)."""
    runtime: Runtime = request.app.state.runtime
    return runtime


def _require(allowed: frozenset[Role], what: str, optional: bool = False
             ) -> Callable[..., Awaitable[Role | None]]:
    """A dependency giving the caller's role; 401 without a valid token (optional: None
    when no token is sent at all), 403 for a role not in allowed."""
    async def check(request: Request, credentials: Annotated[
            HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> Role | None:
        if credentials is None:
            if optional:
                return None
            raise HTTPException(status.HTTP_401_UNAUTHORIZED,
                                "no token: send 'Authorization: Bearer <token>'",
                                headers={"WWW-Authenticate": "Bearer"})
        role = (await get_runtime(request)).tokens.role_of(credentials.credentials)
        if role is None:
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "unknown token",
                                headers={"WWW-Authenticate": "Bearer"})
        if role not in allowed:
            raise HTTPException(status.HTTP_403_FORBIDDEN,
                                f"role {role.value} may not {what}; needs "
                                f"{' or '.join(sorted(r.value for r in allowed))}")
        return role
    return check


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
Viewer = Annotated[Role, Depends(_require(VIEW, "view"))]
MaybeViewer = Annotated[Role | None, Depends(_require(VIEW, "view", optional=True))]
Operator = Annotated[Role, Depends(_require(OPERATE, "drive the robot, run trials or change "
                                                      "the configuration"))]
Researcher = Annotated[Role, Depends(_require(RESEARCH, "download data or reports"))]
