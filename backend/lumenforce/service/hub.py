"""Fan-out of live messages to websocket clients, newest wins, no unbounded queue.

`Hub.publish` may be called from any thread: the message is JSON-encoded there (once, off the
event loop) and handed to the event loop with `call_soon_threadsafe`. Each subscriber holds one
slot per message key (the message "type"; alarms per kind and device, so a device alarm never
hides the CF alarm): a message replaces the one of its key that the client has not taken yet
(counted in `Subscription.superseded`), so a slow client gets the newest data and skips the
rest, and memory per client is bounded by the number of keys.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import AsyncIterator, Iterable
from contextlib import asynccontextmanager
from typing import Any

from lumenforce.errors import LumenForceError

REPLAY_TYPES = ("robot", "alarm", "cf_map", "health", "image")
"""Message types whose newest message a new subscriber receives at once (state, not stream)."""


class HubError(LumenForceError, ValueError):
    """A message the hub cannot carry (no "type", not JSON-encodable, NaN)."""


def message_key(message: dict[str, Any]) -> str:
    """The slot of a message: its type; alarms per kind and device."""
    kind = message.get("type")
    if not isinstance(kind, str) or not kind:
        raise HubError(f"message has no \"type\" string: {sorted(message)[:8]}")
    if kind == "alarm":
        return f"alarm:{message.get('kind', '')}:{message.get('device', '')}"
    return kind


class Envelope:
    """One published message: its slot key, the dict, its JSON text and publish time (unix s)."""

    __slots__ = ("key", "message", "published_unix_s", "text")

    def __init__(self, message: dict[str, Any]) -> None:
        self.key = message_key(message)
        self.published_unix_s = time.time()
        # every message says when what it carries was captured (a frame: its camera time;
        # anything else: now), so that a client can tell a stale number from a live one
        message.setdefault("captured_unix_s", round(self.published_unix_s, 6))
        self.message = message
        try:
            self.text = json.dumps(message, separators=(",", ":"), allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise HubError(f"{self.key} message is not plain JSON ({exc})") from None

    @property
    def captured_unix_s(self) -> float:
        value = self.message.get("captured_unix_s")
        return float(value) if isinstance(value, int | float) else self.published_unix_s


class Subscription:
    """One client's newest-wins slots; use `next()` (dicts) or `next_text()` (JSON strings)."""

    def __init__(self) -> None:
        self._slots: dict[str, Envelope] = {}
        self._ready = asyncio.Event()
        self.superseded = 0  # messages replaced before this client took them
        self.stale_dropped = 0  # streamed messages too old to send when their turn came
        self.delivered = 0
        self.closed = False

    def close(self) -> None:
        """The client went away: a waiting next() returns (empty) at once, and so do later
        ones."""
        self.closed = True
        self._ready.set()

    def _put(self, envelope: Envelope) -> None:
        if self._slots.pop(envelope.key, None) is not None:
            self.superseded += 1
        self._slots[envelope.key] = envelope  # re-inserted: the order is arrival order
        self._ready.set()

    async def next_envelopes(self, timeout_s: float | None = None) -> list[Envelope]:
        """The pending newest messages, oldest first; waits for one (at most timeout_s: then
        an empty list)."""
        if not self._slots:
            if self.closed:
                return []
            self._ready.clear()
            if timeout_s is None:  # no timer task: the common, per-batch path
                await self._ready.wait()
                return self._take()
            try:
                await asyncio.wait_for(self._ready.wait(), timeout_s)
            except TimeoutError:
                return []
        return self._take()

    def _take(self) -> list[Envelope]:
        out = list(self._slots.values())
        self._slots.clear()
        self._ready.clear()
        self.delivered += len(out)
        return out

    async def next(self, timeout_s: float | None = None) -> list[dict[str, Any]]:
        """The pending newest messages as dicts, oldest first."""
        return [e.message for e in await self.next_envelopes(timeout_s)]

    async def next_text(self, timeout_s: float | None = None) -> list[str]:
        """The pending newest messages as JSON text (encoded once for all clients)."""
        return [e.text for e in await self.next_envelopes(timeout_s)]

    @property
    def pending(self) -> int:
        return len(self._slots)


class Hub:
    """Thread-safe publish, newest-wins delivery to asyncio subscribers.

    loop: the event loop the subscribers run on; None: bound by the first `subscribe()`.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop | None = None,
                 replay_types: Iterable[str] = REPLAY_TYPES) -> None:
        self._lock = threading.Lock()
        self._latest: dict[str, Envelope] = {}
        self._subscribers: set[Subscription] = set()
        self._loop = loop
        self._loop_thread: int | None = None
        self._replay = frozenset(replay_types)
        self.published = 0

    @property
    def clients(self) -> int:
        """How many subscribers are connected."""
        return len(self._subscribers)

    def publish(self, message: dict[str, Any]) -> Envelope:
        """Offer a message to every subscriber (from any thread); kept as the newest of its key.
        Raises HubError for a message without "type" or not JSON-encodable (NaN included)."""
        envelope = Envelope(message)
        with self._lock:
            self._latest[envelope.key] = envelope
            self.published += 1
            loop, subscribed = self._loop, bool(self._subscribers)
        if loop is None or not subscribed or loop.is_closed():
            return envelope
        if threading.get_ident() == self._loop_thread:
            self._deliver(envelope)
        else:
            try:
                loop.call_soon_threadsafe(self._deliver, envelope)
            except RuntimeError:  # the loop closed in between: nobody to deliver to
                pass
        return envelope

    def _deliver(self, envelope: Envelope) -> None:
        for subscriber in tuple(self._subscribers):
            subscriber._put(envelope)

    def latest(self, message_type: str) -> dict[str, Any] | None:
        """The newest published message of a type (for alarms: of any kind), or None."""
        with self._lock:
            found = [e for e in self._latest.values() if e.message["type"] == message_type]
        return max(found, key=lambda e: e.published_unix_s).message if found else None

    def latest_messages(self, types: Iterable[str] | None = None) -> list[dict[str, Any]]:
        """The newest message of every key whose type is in types (default: the replay
        types), oldest first."""
        wanted = self._replay if types is None else frozenset(types)
        with self._lock:
            found = [e for e in self._latest.values() if e.message["type"] in wanted]
        return [e.message for e in sorted(found, key=lambda e: e.published_unix_s)]

    @asynccontextmanager
    async def subscribe(self, replay: bool = True) -> AsyncIterator[Subscription]:
        """A subscription for the life of the context (call from the event loop); with replay,
        it starts with the newest state messages (robot, alarms, CF map, health, image)."""
        loop = asyncio.get_running_loop()
        subscription = Subscription()
        with self._lock:
            if self._loop is not loop and not self._subscribers:
                self._loop = loop
            if self._loop is not loop:
                raise HubError("Hub.subscribe: the hub serves another event loop")
            self._loop_thread = threading.get_ident()
            if replay:
                for envelope in sorted(self._latest.values(), key=lambda e: e.published_unix_s):
                    if envelope.message["type"] in self._replay:
                        subscription._put(envelope)
            self._subscribers.add(subscription)
        try:
            yield subscription
        finally:
            with self._lock:
                self._subscribers.discard(subscription)
