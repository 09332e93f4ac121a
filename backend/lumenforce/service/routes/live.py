"""Websocket /ws/live: a hello, then the Hub's messages (frame, ft, robot, alarm, image,
cf_map, health) as JSON text, newest wins (a slow client skips to the newest). Authenticated
by `?token=` (or an Authorization header); a bad token closes the handshake with 1008, and
so does a browser page of another origin (the Origin header must name this service's host).

Stale data is never sent as if live: a frame or an image older than STALE_S when its turn
comes is dropped (the client gets the next, newer one), and a client whose sends stall for
SEND_TIMEOUT_S (it does not read; the kernel's buffers are full) is closed with 1013 so that
it reconnects to live data instead of reading seconds-old forces."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from urllib.parse import urlsplit

from fastapi import APIRouter, WebSocket, WebSocketDisconnect, status

from lumenforce.service.auth import bearer_token
from lumenforce.service.runtime import Runtime

router = APIRouter(tags=["live"])

STALE_S = 1.0
SEND_TIMEOUT_S = 2.0
STREAMED = frozenset({"frame", "image", "ft"})  # state messages are always sent (the newest)


def is_stale(message_type: str, captured_unix_s: float, now_unix_s: float) -> bool:
    """A streamed message (frame, image, F/T) older than STALE_S is not sent as live; state
    messages always go (each is the newest of its kind)."""
    return message_type in STREAMED and now_unix_s - captured_unix_s > STALE_S


def origin_allowed(origin: str | None, host: str | None) -> bool:
    """A websocket may come from no browser (no Origin) or from a page of this service."""
    if not origin:
        return True
    if not host:
        return False
    netloc = urlsplit(origin).netloc.lower()
    return netloc == host.lower()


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
    if not origin_allowed(websocket.headers.get("origin"), websocket.headers.get("host")):
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION,
                              reason="the page's origin is not this service")
        return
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
                for envelope in await subscription.next_envelopes():
                    if is_stale(envelope.message["type"], envelope.captured_unix_s,
                                time.time()):
                        subscription.stale_dropped += 1
                        continue
                    try:
                        await asyncio.wait_for(websocket.send_text(envelope.text),
                                               SEND_TIMEOUT_S)
                    except TimeoutError:
                        with contextlib.suppress(Exception):  # its buffers may be full too
                            await asyncio.wait_for(websocket.close(
                                code=status.WS_1013_TRY_AGAIN_LATER,
                                reason="the client does not read its messages"), 0.5)
                        return
    except (WebSocketDisconnect, RuntimeError):
        pass  # the client went away mid-send
    finally:
        closed.cancel()
