"""Websocket /ws/live: a hello, then the Hub's messages (frame, ft, robot, alarm, image,
cf_map, health) as JSON text, newest wins (a slow client skips to the newest). Authenticated
by `?token=` (or an Authorization header); a bad token closes the handshake with 1008."""

from __future__ import annotations

import asyncio
import json

from fastapi import APIRouter, WebSocket, WebSocketDisconnect, status

from lumenforce.service.auth import bearer_token
from lumenforce.service.runtime import Runtime

router = APIRouter(tags=["live"])


async def _until_closed(websocket: WebSocket) -> None:
    """Read (and ignore) client messages until the client goes away."""
    try:
        while True:
            await websocket.receive_text()
    except (WebSocketDisconnect, RuntimeError):
        return


@router.websocket("/ws/live")
async def live(websocket: WebSocket, token: str | None = None) -> None:
    runtime: Runtime = websocket.app.state.runtime
    role = runtime.tokens.role_of(token or bearer_token(websocket.headers.get("authorization")))
    if role is None:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION,
                              reason="no or unknown token: connect with ?token=<token>")
        return
    await websocket.accept()
    closed = asyncio.ensure_future(_until_closed(websocket))
    try:
        async with runtime.hub.subscribe(replay=True) as subscription:
            # a client that goes away ends the subscription's wait; no task or timer per
            # batch (at 20 clients x ~120 messages/s that overhead delayed the frames)
            closed.add_done_callback(lambda _: subscription.close())
            await websocket.send_text(json.dumps(runtime.hello(role.value), allow_nan=False))
            while not subscription.closed:
                for text in await subscription.next_text():
                    await websocket.send_text(text)
    except (WebSocketDisconnect, RuntimeError):
        pass  # the client went away mid-send
    finally:
        closed.cancel()
