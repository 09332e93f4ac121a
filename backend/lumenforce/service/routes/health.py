"""GET /api/health: the devices, the loop, the recorder and the connected clients."""

from __future__ import annotations

from fastapi import APIRouter

from lumenforce.service.routes.deps import RuntimeDep, Viewer
from lumenforce.service.schemas import HealthPublic

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health", response_model=HealthPublic, summary="Service and device health")
def health(runtime: RuntimeDep, _: Viewer) -> HealthPublic:
    """Status of camera, robot and F/T sensor (simulated ones say so), the loop rate and
    latency, the recorder's backlog and the websocket clients."""
    return HealthPublic.model_validate(runtime.health())
