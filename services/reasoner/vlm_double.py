"""A real HTTP test double of the OpenAI chat-completions protocol, for tests and benchmarks.

``ChatServer(policy)`` serves ``POST /v1/chat/completions`` on 127.0.0.1 (port 0: a free port)
with the stdlib ``http.server`` (HTTP/1.1 keep-alive, Nagle off). ``policy(body) -> Reply``
decides each answer: a good JSON answer, a malformed one, an HTTP error, a delay, a body that
trickles in, or a 400 for a ``response_format`` the "server" does not support. Every request
body and header set is recorded.
"""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

_CANDIDATE = re.compile(r"\[(\d+)\] (person|object)")


@dataclass
class Reply:
    status: int = 200
    content: str | None = None  # the assistant message text (wrapped in a completions response)
    raw: bytes | None = None  # or the exact body
    delay_s: float = 0.0  # before the headers
    trickle_s: float = 0.0  # between body chunks of 16 bytes


def completion(content: str, model: str = "double") -> bytes:
    return json.dumps(
        {
            "id": "chatcmpl-double",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": model,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 0, "completion_tokens": 0, "total_tokens": 0},
        }
    ).encode()


def user_text(body: dict[str, Any]) -> str:
    parts = body["messages"][-1]["content"]
    return parts if isinstance(parts, str) else "".join(p.get("text", "") for p in parts if p.get("type") == "text")


def first_candidate(body: dict[str, Any]) -> Reply:
    """A well-behaved model: answers the first candidate listed in the description."""
    found = _CANDIDATE.search(user_text(body))
    if not found:
        return Reply(content='{"mark": 1, "category": "person", "reason": "nothing listed"}')
    mark, category = int(found.group(1)), found.group(2)
    return Reply(content=json.dumps({"mark": mark, "category": category, "reason": "first listed candidate"}))


@dataclass
class Recorded:
    path: str
    headers: dict[str, str]
    body: dict[str, Any]


@dataclass
class ChatServer:
    """Run with ``with ChatServer(policy) as server: server.base_url``."""

    policy: Callable[[dict[str, Any]], Reply] = first_candidate
    requests: list[Recorded] = field(default_factory=list)

    def __post_init__(self) -> None:
        outer = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"
            disable_nagle_algorithm = True

            def log_message(self, *args: Any) -> None:  # keep test output quiet
                pass

            def do_POST(self) -> None:  # noqa: N802 (stdlib name)
                length = int(self.headers.get("Content-Length", 0))
                body = json.loads(self.rfile.read(length) or b"{}")
                outer.requests.append(Recorded(self.path, dict(self.headers), body))
                if not self.path.rstrip("/").endswith("/chat/completions"):
                    return self._send(Reply(404, raw=b'{"error": "not found"}'))
                self._send(outer.policy(body))

            def _send(self, reply: Reply) -> None:
                if reply.delay_s:
                    time.sleep(reply.delay_s)
                data = reply.raw if reply.raw is not None else completion(reply.content or "")
                try:
                    self.send_response(reply.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    for i in range(0, len(data), 16 if reply.trickle_s else len(data) or 1):
                        self.wfile.write(data[i : i + 16] if reply.trickle_s else data)
                        self.wfile.flush()
                        if reply.trickle_s:
                            time.sleep(reply.trickle_s)
                        else:
                            break
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (budget): that is the point of slow replies

        self._server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, name="chat-double", daemon=True)

    @property
    def base_url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/v1"

    def __enter__(self) -> ChatServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._server.shutdown()
        self._server.server_close()
