"""GET /api/health: liveness for anyone; with a token, the devices, the loop, the recorder
and the connected clients."""

from __future__ import annotations

from fastapi import APIRouter

from lumenforce.service.routes.deps import MaybeViewer, RuntimeDep
from lumenforce.service.schemas import HealthPublic, Liveness

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health", response_model=HealthPublic | Liveness,
            summary="Liveness, or with a token the service and device health")
async def health(runtime: RuntimeDep, role: MaybeViewer) -> HealthPublic | Liveness:
    """Without a token: `{"status": "ok"}` while the service answers (for container and
    load-balancer health checks). With any role's token: the status of camera, robot and
    F/T sensor (simulated ones say so), the loop rate and latency, the recorder's backlog
    and the websocket clients. An unknown token is still refused."""
    if role is None:
        return Liveness(status="ok")
    return HealthPublic.model_validate(runtime.health())
