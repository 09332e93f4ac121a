"""The FastAPI app of `lumenforce serve`: `create_app(runtime)`.

The lifespan starts the Runtime (database, devices, loop) and closes it on shutdown. Every
error leaves as JSON `{"detail": "..."}` naming the problem: bad input is a 4xx (malformed
JSON 400, wrong types or values 422, unknown ids 404, state conflicts 409, oversized bodies
413); a failing device is a 503. The dashboard (frontend/) is served at / when it exists.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from lumenforce import __version__
from lumenforce.analysis.config import TrialConfigError
from lumenforce.core import limits
from lumenforce.devices.protocols import DeviceError, DeviceStateError, DeviceValueError
from lumenforce.errors import FieldError, LumenForceError
from lumenforce.service.http_edges import (
    BodySizeLimit,
    DashboardMount,
    TokenGate,
    documented_openapi,
)
from lumenforce.service.jog import JogStateError, JogValueError
from lumenforce.service.rig_file import RigFileError
from lumenforce.service.routes import configuration, docs, ft, health, live, robot, trials
from lumenforce.service.runtime import Runtime, RuntimeStateError
from lumenforce.service.storage.errors import (
    StorageError,
    TrialNotFound,
    TrialStateError,
    TrialValueError,
    UploadStorageError,
)

log = logging.getLogger(__name__)

FRONTEND_DIR = Path(__file__).resolve().parents[3] / "frontend"
"""The repository's frontend/ folder (backend/lumenforce/service/app.py -> repo root)."""

# (error class, HTTP status), most specific first
ERROR_STATUS: tuple[tuple[type[Exception], int], ...] = (
    (TrialNotFound, status.HTTP_404_NOT_FOUND),
    (TrialStateError, status.HTTP_409_CONFLICT),
    (TrialValueError, status.HTTP_422_UNPROCESSABLE_CONTENT),
    (StorageError, status.HTTP_503_SERVICE_UNAVAILABLE),  # UploadStorageError: see status_of
    (JogValueError, status.HTTP_422_UNPROCESSABLE_CONTENT),
    (JogStateError, status.HTTP_409_CONFLICT),
    (DeviceValueError, status.HTTP_422_UNPROCESSABLE_CONTENT),
    (DeviceStateError, status.HTTP_409_CONFLICT),
    (DeviceError, status.HTTP_503_SERVICE_UNAVAILABLE),
    (RuntimeStateError, status.HTTP_409_CONFLICT),
    (RigFileError, status.HTTP_409_CONFLICT),
    (TrialConfigError, status.HTTP_422_UNPROCESSABLE_CONTENT),
    (FieldError, status.HTTP_422_UNPROCESSABLE_CONTENT),
    (LumenForceError, status.HTTP_400_BAD_REQUEST),
)


def status_of(exc: Exception) -> int:
    """The HTTP status of one of our errors."""
    if isinstance(exc, UploadStorageError) and exc.full:
        return status.HTTP_507_INSUFFICIENT_STORAGE
    for cls, code in ERROR_STATUS:
        if isinstance(exc, cls):
            return code
    return status.HTTP_500_INTERNAL_SERVER_ERROR


def _where(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc if p != "body"]
    return ".".join(parts) if parts else "body"


# what a refused key means to the one who sent it (beyond pydantic's words)
_KEY_HINTS = {
    "roadmap": "the roadmap is recaptured with POST /api/config/roadmap, not set here",
}
_VALUE_HINTS = {
    "blur_ksize": f"must be an odd number of pixels in {limits.BLUR_KSIZE_PX.describe()}",
}
_UNIONS = {
    # a body that is one of several shapes: say what the shapes are, then the problem
    ("ScaleCalibrationIn", "HomographyCalibrationIn"):
        "give exactly one of mm_per_px (a number, mm per pixel) and homography (a 3x3 "
        "matrix: three rows of three numbers, pixels -> mm)",
}


def _problem(err: dict[str, Any]) -> str:
    loc = tuple(err.get("loc", ()))
    where = _where(loc)
    key = str(loc[-1]) if loc else ""
    if err.get("type") == "missing" and loc == ("body",):
        return "body: a JSON body is required"
    if err.get("type") == "extra_forbidden":
        hint = _KEY_HINTS.get(key, "not one of this request's keys")
        return f"{where}: unknown key ({hint})"
    if key in _VALUE_HINTS and err.get("type") != "missing":
        return f"{where}: {_VALUE_HINTS[key]} (got {err.get('input')!r})"
    if err.get("type") == "value_error" and "error" in (err.get("ctx") or {}):
        return f"{where}: {err['ctx']['error']}"  # ours: it names the value
    got = f" (got {err['input']!r})" if "input" in err and err["type"] != "missing" else ""
    return f"{where}: {err.get('msg', 'invalid')}{got}"


def describe_request_error(exc: RequestValidationError) -> tuple[int, str]:
    """(status, message): malformed JSON is a 400, everything else a 422 naming the field."""
    errors = list(exc.errors())
    for err in errors:
        if err.get("type") == "json_invalid":
            reason = (err.get("ctx") or {}).get("error", "invalid JSON")
            return status.HTTP_400_BAD_REQUEST, f"malformed JSON body: {reason}"
    lead = ""
    for members, text in _UNIONS.items():
        tagged = [e for e in errors if len(e.get("loc", ())) > 1 and e["loc"][1] in members]
        if tagged:
            lead = f"body: {text}: "
            for e in tagged:  # the member's name is no field of the body
                e["loc"] = (e["loc"][0], *e["loc"][2:])
    parts = [_problem(err) for err in errors[:3]]
    more = f" (and {len(errors) - 3} more problem(s))" if len(errors) > 3 else ""
    return status.HTTP_422_UNPROCESSABLE_CONTENT, (lead + "; ".join(parts))[:2000] + more


def _install_error_handlers(app: FastAPI) -> None:
    async def validation(_: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, RequestValidationError)
        code, message = describe_request_error(exc)
        return JSONResponse({"detail": message}, status_code=code)

    async def ours(request: Request, exc: Exception) -> JSONResponse:
        code = status_of(exc)
        if code >= 500:
            log.warning("%s %s: %s", request.method, request.url.path, exc)
        return JSONResponse({"detail": str(exc) or type(exc).__name__}, status_code=code)

    app.add_exception_handler(RequestValidationError, validation)
    app.add_exception_handler(LumenForceError, ours)


def create_app(runtime: Runtime, frontend_dir: Path | None = FRONTEND_DIR) -> FastAPI:
    """The service's ASGI app on `runtime` (started by the lifespan, closed on shutdown).
    frontend_dir: served at / when it holds an index.html (None: no dashboard)."""

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        if not runtime.started:  # `lumenforce serve` starts it before it listens
            runtime.start()
        try:
            yield
        finally:
            runtime.close()

    app = FastAPI(title="LumenForce", version=__version__, lifespan=lifespan,
                  summary="Live guidewire contact forces, robot jog and trial recording",
                  description="Bearer tokens: viewer (dashboard), operator (robot, trials, "
                              "configuration), researcher (downloads, reports). Websocket: "
                              "/ws/live?token=<token>.",
                  docs_url=None, redoc_url=None)
    app.state.runtime = runtime
    _install_error_handlers(app)
    for module in (health, trials, robot, ft, configuration, live, docs):
        app.include_router(module.router)
    rig_limits = runtime.config.robot.robot_limits()
    app.openapi = documented_openapi(app, {  # type: ignore[method-assign]
        "insertion_mm_s": rig_limits.max_insertion_mm_s,
        "rotation_deg_s": rig_limits.max_rotation_deg_s})
    app.add_middleware(BodySizeLimit, max_bytes=runtime.max_upload_bytes)
    app.add_middleware(TokenGate, tokens=lambda: runtime.tokens)
    if frontend_dir is not None and (frontend_dir / "index.html").is_file():
        app.router.routes.append(DashboardMount(
            "/", app=StaticFiles(directory=frontend_dir, html=True), name="frontend"))
    return app

