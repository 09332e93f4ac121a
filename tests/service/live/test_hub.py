"""Hub: newest wins per key, alarms per kind, replay, thread-safe publish, JSON only."""

import asyncio
import math
import threading

import pytest

from lumenforce.service.hub import Hub, HubError


def _unstamped(message: dict) -> dict:
    """A delivered message without the hub's capture stamp (tested on its own below)."""
    message = dict(message)
    assert isinstance(message.pop("captured_unix_s"), float)
    return message


async def test_a_slow_client_gets_only_the_newest_message_of_each_type():
    hub = Hub()
    async with hub.subscribe() as sub:
        for k in range(100):
            hub.publish({"type": "ft", "k": k})
        hub.publish({"type": "frame", "frame": 7})
        hub.publish({"type": "ft", "k": 100})
        got = await sub.next(1.0)
    assert [_unstamped(m) for m in got] == [{"type": "frame", "frame": 7},
                                            {"type": "ft", "k": 100}]  # oldest first
    assert sub.superseded == 100


async def test_alarms_of_different_kinds_do_not_replace_each_other():
    hub = Hub()
    async with hub.subscribe() as sub:
        hub.publish({"type": "alarm", "kind": "cf_limit", "active": True})
        hub.publish({"type": "alarm", "kind": "device", "device": "camera", "active": True})
        hub.publish({"type": "alarm", "kind": "device", "device": "robot", "active": False})
        got = await sub.next(1.0)
    assert len(got) == 3


async def test_new_subscribers_get_the_state_messages_but_not_old_frames():
    hub = Hub()
    hub.publish({"type": "robot", "insertion_mm": 1.0})
    hub.publish({"type": "frame", "frame": 1})
    hub.publish({"type": "alarm", "kind": "cf_limit", "active": True})
    async with hub.subscribe() as sub:
        got = await sub.next(1.0)
    assert [m["type"] for m in got] == ["robot", "alarm"]
    assert _unstamped(hub.latest("frame")) == {"type": "frame", "frame": 1}
    assert hub.clients == 0


async def test_publish_from_other_threads_is_delivered_on_the_loop():
    hub = Hub()
    async with hub.subscribe() as a, hub.subscribe() as b:
        assert hub.clients == 2

        def worker(name: str) -> None:
            for k in range(200):
                hub.publish({"type": name, "k": k})

        threads = [threading.Thread(target=worker, args=(f"t{i}",)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        seen: dict[str, int] = {}
        for _ in range(50):
            for m in await a.next(0.05):
                seen[m["type"]] = m["k"]
            if len(seen) == 4 and all(v == 199 for v in seen.values()):
                break
        assert seen == {f"t{i}": 199 for i in range(4)}
        assert b.pending <= 4  # bounded by the number of keys, whatever was published


async def test_next_times_out_with_nothing():
    hub = Hub()
    async with hub.subscribe() as sub:
        assert await sub.next(0.01) == []


async def test_text_is_encoded_once_and_nan_is_refused():
    hub = Hub()
    envelope = hub.publish({"type": "ft", "f_N": 0.5, "captured_unix_s": 12.5})
    assert envelope.text == '{"type":"ft","f_N":0.5,"captured_unix_s":12.5}'
    with pytest.raises(HubError, match="ft"):
        hub.publish({"type": "ft", "f_N": math.nan})
    with pytest.raises(HubError, match="type"):
        hub.publish({"f_N": 1.0})


async def test_publish_without_subscribers_only_keeps_the_latest():
    hub = Hub()
    for k in range(10):
        hub.publish({"type": "robot", "k": k})
    assert _unstamped(hub.latest("robot")) == {"type": "robot", "k": 9}
    await asyncio.sleep(0)
