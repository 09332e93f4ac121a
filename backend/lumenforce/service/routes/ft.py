"""The F/T sensor: its tare (the bias subtracted from every sample) and taking a new one."""

from __future__ import annotations

from fastapi import APIRouter

from lumenforce.service.routes.deps import Operator, RuntimeDep, Viewer
from lumenforce.service.schemas import Problem, TarePublic, TareRequest

router = APIRouter(prefix="/api/ft", tags=["ft_sensor"],
                   responses={401: {"model": Problem}, 403: {"model": Problem}})


@router.get("/tare", response_model=TarePublic, summary="The F/T bias now subtracted")
def tare_state(runtime: RuntimeDep, _: Viewer) -> TarePublic:
    return TarePublic.model_validate(runtime.loop.tare.state().as_dict())


@router.post("/tare", response_model=TarePublic, summary="Tare the F/T sensor (about 1 s)",
             responses={409: {"model": Problem, "description": "no F/T sensor, or the live "
                                                           "estimate shows the wire touching "
                                                           "the wall (or cannot tell)"},
                        503: {"model": Problem, "description": "no samples came"}})
def tare(runtime: RuntimeDep, _: Operator, body: TareRequest | None = None) -> TarePublic:
    """Average the unloaded sensor for duration_s and subtract it from every later sample
    (the websocket, the dashboard and resultant.csv, which keeps the bias used per row).
    Answers when the tare is taken."""
    request = body or TareRequest()
    return TarePublic.model_validate(runtime.tare_ft(request.duration_s, request.force))
