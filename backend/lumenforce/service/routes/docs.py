"""/docs: the API reference (Swagger UI) from the vendored copy in frontend/vendor, so it works
offline (FastAPI's default loads it from a CDN)."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse

VENDOR_DIR = Path(__file__).resolve().parents[4] / "frontend" / "vendor"
FILES = {"swagger-ui-bundle.js": "text/javascript", "swagger-ui.css": "text/css"}
# a 1x1 transparent PNG: no favicon request leaves the machine
FAVICON = ("data:image/png;base64,iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAQAAAC1HAwCAAAAC0lEQVR4"
           "nGNgYAAAAAMAASsJTYQAAAAASUVORK5CYII=")

router = APIRouter(include_in_schema=False)


@router.get("/docs")
def swagger_ui() -> HTMLResponse:
    return get_swagger_ui_html(openapi_url="/openapi.json", title="LumenForce API",
                               swagger_js_url="/docs/static/swagger-ui-bundle.js",
                               swagger_css_url="/docs/static/swagger-ui.css",
                               swagger_favicon_url=FAVICON)


@router.get("/docs/static/{name}")
def swagger_asset(name: str) -> FileResponse:
    path = VENDOR_DIR / name
    if name not in FILES or not path.is_file():
        raise HTTPException(404, f"no such API reference file: {name}")
    return FileResponse(path, media_type=FILES[name])
