"""Configuration the operator changes while the service runs: calibration (a scale, a matrix, an
uploaded calibration JSON or checkerboard images), guidewire profile (built-in or an uploaded
EI CSV), segmentation, the roadmap (recaptured or uploaded) and the CF limit. Changes apply to
the next analysed frame; POST /api/config/persist writes them back to RIG.toml."""

from __future__ import annotations

import json
from typing import Annotated, Any

import cv2
from fastapi import APIRouter, Body, HTTPException, Query, Request, Response, status
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser

from lumenforce.analysis.config import describe_validation_error
from lumenforce.core import limits
from lumenforce.core.profiles import ALIASES, PROFILES
from lumenforce.service.routes.deps import Operator, RuntimeDep, Viewer
from lumenforce.service.schemas import (
    CalibrationIn,
    CalibrationPublic,
    CheckerboardCalibrationPublic,
    GuidewireProfileIn,
    GuidewirePublic,
    Problem,
    RoadmapPublic,
    SafetyIn,
    SafetyPublic,
    SegmentationIn,
    SegmentationPublic,
)

router = APIRouter(prefix="/api/config", tags=["configuration"],
                   responses={401: {"model": Problem}, 403: {"model": Problem}})
_BAD: dict[int | str, dict[str, Any]] = {code: {"model": Problem} for code in (400, 413, 422)}


@router.get("/calibration", response_model=CalibrationPublic, summary="Calibration in use")
def get_calibration(runtime: RuntimeDep, _: Viewer) -> CalibrationPublic:
    return CalibrationPublic.model_validate(runtime.calibration_info())


@router.put("/calibration", response_model=CalibrationPublic, responses=_BAD,
            summary="Set the pixel -> mm calibration")
def put_calibration(body: CalibrationIn, runtime: RuntimeDep, _: Operator
                    ) -> CalibrationPublic:
    """A scale {"mm_per_px": s} or a plane homography {"homography": [[..],[..],[..]]}."""
    runtime.set_calibration(body.model_dump())
    return CalibrationPublic.model_validate(runtime.calibration_info())


_NAME = Annotated[str | None, Query(max_length=200, description="the uploaded file's name")]
_CALIBRATION_FILE_BODY: dict[str, Any] = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"type": "object"}, "example": {
        "homography_px_to_mm": [[0.05, 0, 0], [0, 0.05, 0], [0, 0, 1]],
        "camera_matrix": None, "dist_coeffs": None}}}}}
_CHECKERBOARD_BODY: dict[str, Any] = {"requestBody": {"required": True, "content": {
    "multipart/form-data": {"schema": {"type": "object", "required": ["images"], "properties": {
        "images": {"type": "array", "items": {"type": "string", "format": "binary"},
                   "minItems": 1, "maxItems": int(limits.CHECKERBOARD_IMAGES.hi)}}}}}}}
_ROADMAP_TYPES = ("image/png", "image/jpeg", "image/bmp", "image/tiff",
                  "application/octet-stream")
_ROADMAP_BODY: dict[str, Any] = {"requestBody": {"required": True, "content": {
    kind: {"schema": {"type": "string", "format": "binary"}} for kind in _ROADMAP_TYPES}}}


@router.put("/calibration/file", response_model=CalibrationPublic, responses=_BAD,
            openapi_extra=_CALIBRATION_FILE_BODY, summary="Upload a calibration JSON")
async def put_calibration_file(request: Request, runtime: RuntimeDep, _: Operator,
                               name: _NAME = None) -> CalibrationPublic:
    """A calibration file as `lumenforce calibrate` writes it (homography_px_to_mm, and
    camera_matrix with dist_coeffs for a lens model), read as [calibration] file is; kept in
    the data folder so that Write to RIG.toml can name it. Its image_size must be the
    camera's frame size."""
    data = await _read_limited(request, runtime.max_upload_bytes)
    if not data.strip():
        raise HTTPException(400, "empty upload: send the calibration JSON as the request body")
    return CalibrationPublic.model_validate(
        await _in_thread(runtime.set_calibration_file, data, name))


@router.post("/calibration/checkerboard", response_model=CheckerboardCalibrationPublic,
             responses=_BAD, openapi_extra=_CHECKERBOARD_BODY,
             summary="Calibrate from checkerboard images")
async def calibrate_checkerboard(
        request: Request, runtime: RuntimeDep, _: Operator,
        board: Annotated[str, Query(max_length=20, description="inner corners COLSxROWS, "
                                    "e.g. 9x6")] = "9x6",
        square_mm: Annotated[float, Query(ge=limits.CHECKER_SQUARE_MM.lo,
                                          le=limits.CHECKER_SQUARE_MM.hi,
                                          description="the squares' side (mm)")] = 10.0,
        ) -> CheckerboardCalibrationPublic:
    """Checkerboard images from this camera (multipart form field `images`, one or more;
    >= 3 for the lens model) calibrated with the code of `lumenforce calibrate`: the first
    image's board defines the phantom plane. The result is kept in the data folder, used at
    once, and answered with its reprojection RMS (px)."""
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if kind != "multipart/form-data":
        raise HTTPException(status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
                            f"Content-Type {kind or 'missing'!r}: send multipart/form-data "
                            "with the images in the field 'images'")
    data = await _read_limited(request, runtime.max_upload_bytes)
    images = await _form_images(request, data)
    return CheckerboardCalibrationPublic.model_validate(
        await _in_thread(runtime.calibrate_checkerboard, images, board, square_mm))


async def _form_images(request: Request, data: bytes) -> list[tuple[str, bytes]]:
    """(file name, bytes) of the form's `images` parts (400 for a malformed form, 422 for
    none or too many)."""
    most = int(limits.CHECKERBOARD_IMAGES.hi)

    async def body() -> Any:
        yield data

    parser = MultiPartParser(request.headers, body(), max_files=most + 1, max_fields=20)
    try:
        form = await parser.parse()
    except MultiPartException as exc:
        raise HTTPException(400, f"malformed multipart form: {exc.message}") from None
    try:
        parts = [p for p in form.getlist("images") if isinstance(p, UploadFile)]
        if not parts:
            raise HTTPException(422, "images: no image in the form field 'images' (send one "
                                "or more checkerboard images)")
        if len(parts) > most:
            raise HTTPException(422, f"images: {len(parts)} images, at most {most}")
        return [(p.filename or "", await p.read()) for p in parts]
    finally:
        await form.close()


@router.get("/roadmap", response_model=RoadmapPublic, summary="The roadmap in use")
def get_roadmap(runtime: RuntimeDep, _: Viewer) -> RoadmapPublic:
    return RoadmapPublic.model_validate(runtime.roadmap_info())


@router.get("/roadmap/image", response_class=Response, summary="The roadmap image in use",
            responses={200: {"content": {"image/png": {}}, "description": "8-bit gray PNG"}})
def get_roadmap_image(runtime: RuntimeDep, _: Viewer) -> Response:
    """The empty-vessel image the analysis segments the walls from, as a lossless PNG."""
    ok, data = cv2.imencode(".png", runtime.settings.roadmap)
    if not ok:  # an 8-bit gray image always encodes
        raise HTTPException(500, "the roadmap could not be encoded as PNG")
    return Response(data.tobytes(), media_type="image/png",
                    headers={"Cache-Control": "no-store"})


@router.put("/roadmap", response_model=RoadmapPublic, responses=_BAD,
            openapi_extra=_ROADMAP_BODY, summary="Upload the roadmap (empty vessel)")
async def upload_roadmap(request: Request, runtime: RuntimeDep, _: Operator,
                         name: _NAME = None) -> RoadmapPublic:
    """An empty-vessel image (PNG, JPEG, BMP, TIFF) at the camera's frame size, used as the
    roadmap from the next frame on and kept in the data folder (Write to RIG.toml names it
    as [segmentation] roadmap); the walls follow it."""
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if kind not in _ROADMAP_TYPES:
        raise HTTPException(status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
                            f"Content-Type {kind or 'missing'!r}: send the image as one of "
                            f"{', '.join(_ROADMAP_TYPES)}")
    data = await _read_limited(request, runtime.max_upload_bytes)
    if not data:
        raise HTTPException(400, "empty upload: send the roadmap image as the request body")
    return RoadmapPublic.model_validate(await _in_thread(runtime.upload_roadmap, data, name))


@router.get("/guidewire", response_model=GuidewirePublic, summary="Guidewire profile in use")
def get_guidewire(runtime: RuntimeDep, _: Viewer) -> GuidewirePublic:
    return GuidewirePublic.model_validate(runtime.guidewire_info())


async def _read_limited(request: Request, limit: int) -> bytes:
    """The request body; 413 as soon as it exceeds `limit` bytes."""
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE,
                                f"upload larger than server.max_upload_bytes = {limit} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


_GUIDEWIRE_BODY: dict[str, Any] = {"requestBody": {"required": True, "content": {
    "text/csv": {"schema": {"type": "string", "minLength": 1}, "example":
                 "distance_from_tip_mm,ei_Nmm2\n0,3.5\n30,150\n"},
    "application/json": {"schema": GuidewireProfileIn.model_json_schema()}}}}


@router.get("/guidewire/library", summary="The built-in guidewire profiles")
def guidewire_library(_: Viewer) -> list[dict[str, Any]]:
    """Every built-in profile with its short names, what it is, where its numbers come from
    (which part is measured, which assumed) and its EI table (distance from the tip mm,
    N mm^2), for picking one and plotting it."""
    aliases: dict[str, list[str]] = {}
    for short, name in ALIASES.items():
        aliases.setdefault(name, []).append(short)
    return [{"name": p.name, "aliases": sorted(aliases.get(p.name, [])),
             "description": p.description, "source": p.source, "provenance": p.provenance,
             "measured_from_tip_mm": p.measured_from_tip_mm, "diameter_mm": p.diameter_mm,
             "ei_profile": [list(row) for row in p.ei_profile]} for p in PROFILES.values()]


@router.post("/persist", responses={409: {"model": Problem, "description": "RIG.toml cannot "
                                                 "be read, written, or would not be valid"}},
             summary="Write the settings in use back into RIG.toml")
def persist(runtime: RuntimeDep, _: Operator) -> dict[str, Any]:
    """[safety], [segmentation], and [calibration] / [guidewire] when they were set here,
    into the RIG.toml the service was started with (comments and other sections kept; the
    old file kept as RIG.toml.bak), so that a restart keeps them."""
    return runtime.persist_settings()


@router.put("/guidewire", response_model=GuidewirePublic, responses=_BAD,
            openapi_extra=_GUIDEWIRE_BODY, summary="Set the guidewire profile")
async def put_guidewire(request: Request, runtime: RuntimeDep, _: Operator,
                        diameter_mm: Annotated[float | None, Query(
                            ge=limits.DIAMETER_MM.lo, le=limits.DIAMETER_MM.hi)] = None,
                        name: Annotated[str | None, Query(max_length=100)] = None
                        ) -> GuidewirePublic:
    """Upload an EI profile CSV (`Content-Type: text/csv`, columns distance_from_tip_mm,
    ei_Nmm2; `?diameter_mm=` the outer diameter) or choose a built-in profile with JSON
    {"profile": name, "diameter_mm": d}. A bad CSV is a 400 naming the line and column."""
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    data = await _read_limited(request, runtime.max_upload_bytes)
    if kind == "application/json":
        try:
            choice = GuidewireProfileIn.model_validate(json.loads(data))
        except json.JSONDecodeError as exc:
            raise HTTPException(400, f"malformed JSON: {exc}") from None
        except ValidationError as exc:
            raise HTTPException(422, _first_error(exc)) from None
        if choice.profile not in PROFILES and choice.profile not in ALIASES:
            known = ", ".join(sorted({*PROFILES, *ALIASES}))
            raise HTTPException(422, f"profile: unknown built-in profile {choice.profile!r}; "
                                f"known: {known} (upload a CSV as text/csv instead)")
        info = await _in_thread(runtime.set_builtin_guidewire, choice.profile,
                                choice.diameter_mm if choice.diameter_mm else diameter_mm)
    elif kind in ("text/csv", "text/plain", "application/octet-stream"):
        if not data.strip():
            raise HTTPException(400, "empty upload: send the EI CSV as the request body")
        info = await _in_thread(runtime.set_guidewire_csv, data, diameter_mm, name)
    else:
        raise HTTPException(status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
                            f"Content-Type {kind or 'missing'!r}: send text/csv (an EI CSV) "
                            "or application/json ({\"profile\": ...})")
    return GuidewirePublic.model_validate(info)


async def _in_thread(fn: Any, *args: Any) -> Any:
    return await run_in_threadpool(fn, *args)


def _first_error(exc: ValidationError) -> str:
    key, reason = describe_validation_error(exc)
    return f"{key}: {reason}" if key else reason


@router.get("/segmentation", response_model=SegmentationPublic,
            summary="Segmentation settings in use")
def get_segmentation(runtime: RuntimeDep, _: Viewer) -> SegmentationPublic:
    return SegmentationPublic.model_validate(runtime.segmentation_info())


@router.put("/segmentation", response_model=SegmentationPublic, responses=_BAD,
            summary="Change segmentation settings")
def put_segmentation(runtime: RuntimeDep, _: Operator,
                     body: Annotated[SegmentationIn, Body(examples=[{  # type: ignore[valid-type]
                         "wire_threshold": "otsu", "contact_distance_px": 3.0}])]
                     ) -> SegmentationPublic:
    """The keys given replace the present ones (the keys of TRIAL.toml [segmentation] except
    roadmap: POST /api/config/roadmap recaptures it); unknown keys are refused."""
    changes = body.model_dump(exclude_unset=True)  # type: ignore[attr-defined]
    return SegmentationPublic.model_validate(runtime.set_segmentation(changes))


@router.post("/roadmap", response_model=RoadmapPublic, responses=_BAD,
             summary="Recapture the roadmap (empty vessel)")
def recapture_roadmap(runtime: RuntimeDep, _: Operator) -> RoadmapPublic:
    """Take the roadmap (the vessel without the wire) from the camera now: the twin renders
    its empty vessel; with a real camera the first frame taken after the request is used, so
    retract the wire first (wire_px > 0 says a wire was seen in it). The walls follow the new
    roadmap; clients get them in a "walls" message."""
    return RoadmapPublic.model_validate(runtime.recapture_roadmap())


@router.get("/safety", response_model=SafetyPublic, summary="CF limit")
def get_safety(runtime: RuntimeDep, _: Viewer) -> SafetyPublic:
    return SafetyPublic.model_validate(runtime.safety_info())


@router.put("/safety", response_model=SafetyPublic, responses=_BAD, summary="Set the CF limit")
def put_safety(body: SafetyIn, runtime: RuntimeDep, _: Operator) -> SafetyPublic:
    """cf_limit_N (N) and stop_on_limit: above the limit an alarm goes out and, if set,
    insertion stops and only retraction is accepted until the force falls. stop_on
    (optional, absent: unchanged): "estimate", insertion stops when a contact's estimated CF
    passes the limit, or "upper", already when the upper bound of its 90 % interval does
    (the amber "may exceed" alarm)."""
    runtime.set_safety(body.cf_limit_N, body.stop_on_limit, body.stop_on)
    return SafetyPublic.model_validate(runtime.safety_info())
