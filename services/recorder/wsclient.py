"""A minimal Foxglove WebSocket client on the standard library (for the view's benchmark and tests).

It speaks what Foxglove speaks to a live server: the ``foxglove.sdk.v1`` subprotocol, JSON
``serverInfo`` and ``advertise`` from the server, a JSON ``subscribe`` from the client, and
binary ``MessageData`` frames (opcode 1, subscription id u32, log time u64, payload).
"""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import threading
import time
from typing import Any

SUBPROTOCOL = "foxglove.sdk.v1"


class WsError(Exception):
    pass


class FoxgloveClient:
    """Connects, records the advertised channels, subscribes, and counts the messages per topic."""

    def __init__(self, host: str, port: int, timeout_s: float = 5.0):
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n"
        )
        self.sock.sendall(request.encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise WsError("connection closed during the handshake")
            head += chunk
        status, _, self._buffer = head.partition(b"\r\n\r\n")
        if b" 101 " not in status.split(b"\r\n", 1)[0]:
            raise WsError(f"handshake refused: {status.splitlines()[0]!r}")
        self.channels: dict[int, dict[str, Any]] = {}
        self.server_info: dict[str, Any] | None = None
        self.counts: dict[str, int] = {}
        self.last: dict[str, bytes] = {}
        self._subs: dict[int, str] = {}
        self._next_sub = 1
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None

    # ----------------------------------------------------------------- frames
    def _read_exact(self, n: int) -> bytes:
        while len(self._buffer) < n:
            chunk = self.sock.recv(max(65536, n - len(self._buffer)))
            if not chunk:
                raise WsError("connection closed")
            self._buffer += chunk
        data, self._buffer = self._buffer[:n], self._buffer[n:]
        return data

    def _frame(self) -> tuple[int, bytes]:
        b0, b1 = self._read_exact(2)
        opcode, n = b0 & 0x0F, b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", self._read_exact(2))[0]
        elif n == 127:
            n = struct.unpack(">Q", self._read_exact(8))[0]
        mask = self._read_exact(4) if b1 & 0x80 else None
        data = self._read_exact(n)
        if mask:
            data = bytes(c ^ mask[i % 4] for i, c in enumerate(data))
        return opcode, data

    def _send(self, opcode: int, data: bytes) -> None:
        mask = os.urandom(4)
        n = len(data)
        header = bytes([0x80 | opcode])
        if n < 126:
            header += bytes([0x80 | n])
        elif n < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", n)
        self.sock.sendall(header + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(data)))

    def send_json(self, message: dict[str, Any]) -> None:
        self._send(0x1, json.dumps(message).encode())

    # ----------------------------------------------------------------- protocol
    def _handle(self, opcode: int, data: bytes) -> None:
        if opcode == 0x1:
            msg = json.loads(data)
            with self._lock:
                if msg.get("op") == "serverInfo":
                    self.server_info = msg
                elif msg.get("op") == "advertise":
                    for ch in msg.get("channels", []):
                        self.channels[int(ch["id"])] = ch
                elif msg.get("op") == "unadvertise":
                    for cid in msg.get("channelIds", []):
                        self.channels.pop(int(cid), None)
        elif opcode == 0x2 and data and data[0] == 0x01:
            sub = struct.unpack_from("<I", data, 1)[0]
            with self._lock:
                topic = self._subs.get(sub)
                if topic is not None:
                    self.counts[topic] = self.counts.get(topic, 0) + 1
                    self.last[topic] = data[13:]
        elif opcode == 0x9:  # ping
            self._send(0xA, data)
        elif opcode == 0x8:
            raise WsError("server closed the connection")

    def _run(self) -> None:
        self.sock.settimeout(0.5)
        while not self._closed.is_set():
            try:
                self._handle(*self._frame())
            except TimeoutError:
                continue
            except (OSError, WsError):
                return

    def start(self) -> FoxgloveClient:
        self._thread = threading.Thread(target=self._run, name="foxglove-client", daemon=True)
        self._thread.start()
        return self

    def wait_for_channels(self, topics: set[str], timeout_s: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if topics <= {c["topic"] for c in self.channels.values()}:
                    return True
            time.sleep(0.05)
        return False

    def subscribe_all(self, skip: tuple[str, ...] = ()) -> list[str]:
        """Subscribe every advertised channel not yet subscribed (topics starting with ``skip`` left out)."""
        subs, topics = [], []
        with self._lock:
            done = set(self._subs.values())
            for cid, ch in self.channels.items():
                if ch["topic"] in done or ch["topic"].startswith(skip):
                    continue
                self._subs[self._next_sub] = ch["topic"]
                subs.append({"id": self._next_sub, "channelId": cid})
                topics.append(ch["topic"])
                self._next_sub += 1
        if subs:
            self.send_json({"op": "subscribe", "subscriptions": subs})
        return topics

    def close(self) -> None:
        self._closed.set()
        try:
            self._send(0x8, b"")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout=2)
        self.sock.close()
