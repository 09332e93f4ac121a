"""Frame age end to end on a real `lumenforce serve`: every message says when its data was
captured, and a client that stops reading is found out (its keepalive pong queues behind the
old frames) and cut, instead of being fed forces that are seconds old."""

from __future__ import annotations

import json
import socket
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from lumenforce.service.process import ServeProcess

SMALL_TWIN = "[camera]\nfps = 15\n[simulation]\nmm_per_px = 0.4\n"
STALL_S = 8.0


def test_every_message_carries_its_capture_time_and_a_stalled_client_is_cut(tmp_path):
    service = ServeProcess(tmp_path, SMALL_TWIN)
    service.start(timeout_s=120, min_frames=5)
    try:
        sock = socket.create_connection(("127.0.0.1", service.port))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 32 * 1024)
        with connect(service.ws_url, sock=sock, max_size=None) as ws:
            hello = json.loads(ws.recv(timeout=30))
            assert hello["type"] == "hello" and abs(hello["server_unix_s"] - time.time()) < 5
            kinds: set[str] = set()
            while not {"frame", "ft", "robot"} <= kinds:
                message = json.loads(ws.recv(timeout=30))
                kinds.add(message["type"])
                assert isinstance(message["captured_unix_s"], float), message["type"]
                assert time.time() - message["captured_unix_s"] < 5.0
            stalled_at = time.time()
            with service.client("viewer") as viewer:  # the client stops reading
                deadline = time.monotonic() + STALL_S + 30
                while viewer.get("/api/health").json()["clients"] > 0:
                    assert time.monotonic() < deadline, "the stalled client was never cut"
                    time.sleep(0.2)  # polling with a deadline
            cut_after_s = time.time() - stalled_at
            newest = 0.0
            try:  # what its buffers still hold, then the end
                while True:
                    message = json.loads(ws.recv(timeout=10))
                    newest = max(newest, message.get("captured_unix_s", 0.0))
            except ConnectionClosed:
                pass
    finally:
        service.stop()
    assert cut_after_s < STALL_S + 20
    # nothing captured after the cut was sent to it
    assert newest < stalled_at + cut_after_s
