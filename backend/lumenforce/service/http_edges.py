"""What every request meets before its route: the token check, the body size limit, a
dashboard mount that leaves /api and /ws to the API, and an OpenAPI document that says what
the API really answers (errors as {"detail": "..."}, 400/401/413/415 included).

Pure ASGI middleware: nothing here reads a body or needs a worker thread.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from starlette.routing import Match, Mount
from starlette.types import ASGIApp, Receive, Scope, Send

from lumenforce.service.auth import Tokens, bearer_token

PUBLIC_API = frozenset({"/api/health"})
"""API paths open without a token (the liveness answer; with a token it gives details)."""


class TokenGate:
    """Refuse an /api request without a known bearer token (401) before its body is read, so a
    malformed body from someone without a token is a 401, not a 400; the roles are checked
    by the routes (403)."""

    def __init__(self, app: ASGIApp, tokens: Callable[[], Tokens]) -> None:
        self.app, self._tokens = app, tokens

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "")
        if scope["type"] == "http" and path.startswith("/api/") and path not in PUBLIC_API:
            headers = dict(scope.get("headers") or [])
            raw = headers.get(b"authorization")
            token = bearer_token(raw.decode("latin-1") if raw else None)
            problem = ("no token: send 'Authorization: Bearer <token>'" if token is None
                       else None if self._tokens().role_of(token) is not None
                       else "unknown token")
            if problem is not None:
                await JSONResponse({"detail": problem}, status_code=401,
                                   headers={"WWW-Authenticate": "Bearer"})(scope, receive, send)
                return
        await self.app(scope, receive, send)


class BodySizeLimit:
    """Refuse a request whose declared Content-Length exceeds `max_bytes` (413) before it is
    read; routes that take uploads also count the streamed bytes."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            length = dict(scope.get("headers") or []).get(b"content-length")
            too_big: str | None = None
            if length is not None:
                try:
                    too_big = (f"request body of {int(length)} bytes is larger than "
                               f"server.max_upload_bytes = {self.max_bytes} bytes"
                               if int(length) > self.max_bytes else None)
                except ValueError:
                    too_big = "Content-Length is not a number"
            if too_big is not None:
                code = 413 if too_big.startswith("request") else 400
                await JSONResponse({"detail": too_big}, status_code=code)(scope, receive, send)
                return
        await self.app(scope, receive, send)


class DashboardMount(Mount):
    """The dashboard's static files at /, but never for /api or /ws paths: those stay the
    API's (an unknown path is its JSON 404, a wrong method its 405 with Allow)."""

    def matches(self, scope: Scope) -> tuple[Match, Scope]:
        path = scope.get("path", "")
        if path.startswith(("/api/", "/ws/")) or path in ("/api", "/ws"):
            return Match.NONE, {}
        return super().matches(scope)


_PROBLEM = {"$ref": "#/components/schemas/Problem"}


def _problem(description: str) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": _PROBLEM}}}


def documented_openapi(app: FastAPI, jog_limits: dict[str, float]
                       ) -> Callable[[], dict[str, Any]]:
    """app.openapi: FastAPI's schema with the error responses as the API sends them: every
    4xx a Problem ({"detail": "text"}); 401 on every protected operation, 400 and 413 on
    every operation with a body, 415 where a media type is chosen; the jog's velocities
    bounded by this rig's robot (jog_limits: insertion_mm_s, rotation_deg_s)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                             description=app.description, routes=app.routes)
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        components.setdefault("Problem", {
            "title": "Problem", "type": "object", "required": ["detail"],
            "properties": {"detail": {"type": "string", "title": "Detail"}}})
        jog = components.get("JogRequest", {}).get("properties", {})
        for key, limit in jog_limits.items():  # the rig's robot, not the physical bound
            if key in jog:
                jog[key].update(minimum=-limit, maximum=limit)
        for path, operations in schema.get("paths", {}).items():
            for operation in operations.values():
                responses = operation.setdefault("responses", {})
                if path in PUBLIC_API and "security" in operation:
                    operation["security"] = [{}, *operation["security"]]  # a token is optional
                if "422" in responses:
                    responses["422"] = _problem("A value that is not acceptable (the detail "
                                                "names the field and the range)")
                if path.startswith("/api/") and path not in PUBLIC_API:
                    responses.setdefault("401", _problem("No token, or an unknown one"))
                if "requestBody" in operation or "parameters" in operation:
                    responses.setdefault("400", _problem("A malformed request (JSON, header)"))
                if "requestBody" in operation:
                    responses.setdefault("413", _problem("The body is larger than "
                                                         "server.max_upload_bytes"))
                    if len(operation["requestBody"].get("content", {})) > 1:
                        responses.setdefault("415", _problem("A media type this operation "
                                                             "does not take"))
        for name in ("HTTPValidationError", "ValidationError"):
            components.pop(name, None)
        app.openapi_schema = schema
        return schema

    return openapi
