"""OpenAI-compatible chat-completions client for gaze reasoning (httpx, images as data URLs).

``VlmClient.choose(prompt, candidates, deadline)`` returns a validated ``VlmAnswer`` or raises
``VlmFault`` with a ``kind``: ``connect`` (refused, DNS), ``timeout``, ``slow`` (the time budget ran
out while the answer trickled in), ``http`` (status >= 400), ``bad_json`` (no JSON object in the
answer), ``bad_answer`` (fields missing or of the wrong type, category not the mark's) or
``bad_mark`` (a mark outside the candidate set). The caller falls back to the rules on any fault.

Structured output: ``response_format`` ``json_schema`` (marks as an enum), ``json_object`` or
``none``; ``auto`` starts with json_schema and steps down when the server rejects it (HTTP 400
naming the field), remembering what worked. The API key travels only in the Authorization
header; it is a SecretStr and never logged: every fault's text (which may quote the server's
answer, and a server may echo the request) has the key and any bearer token redacted.
"""

from __future__ import annotations

import json
import logging
import re
import time
from dataclasses import dataclass
from typing import Any

from pydantic import SecretStr

from common.errors import RgsError
from common.messages import Candidate
from services.reasoner.prompt import Prompt

log = logging.getLogger(__name__)
FORMATS = ("json_schema", "json_object", "none")
_OBJECT = re.compile(r"\{.*\}", re.S)
_BEARER = re.compile(r"(?i)(bearer|authorization|api[-_]?key)([\"']?\s*[:=]?\s*[\"']?\s*(?:bearer\s+)?)([^\s\"',;}]+)")
REDACTED = "[redacted]"


def redact(text: str, secrets: list[str]) -> str:
    """``text`` without any of ``secrets`` and without the value of any bearer token or key field."""
    for secret in secrets:
        if secret:
            text = text.replace(secret, REDACTED)
    return _BEARER.sub(lambda m: m.group(1) + m.group(2) + REDACTED, text)


class VlmFault(RgsError):
    """The VLM gave no usable answer; ``kind`` says why."""

    def __init__(self, kind: str, message: str):
        self.kind = kind
        self.detail = message
        super().__init__(f"{kind}: {message}")


@dataclass
class VlmAnswer:
    mark: int
    category: str
    reason: str
    latency_s: float  # the HTTP exchange alone
    response_format: str


def answer_schema(marks: list[int]) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": {
            "mark": {"type": "integer", "enum": marks},
            "category": {"type": "string", "enum": ["person", "object"]},
            "reason": {"type": "string"},
        },
        "required": ["mark", "category", "reason"],
        "additionalProperties": False,
    }


def response_format_field(mode: str, marks: list[int]) -> dict[str, Any] | None:
    if mode == "json_schema":
        return {
            "type": "json_schema",
            "json_schema": {"name": "gaze_target", "strict": True, "schema": answer_schema(marks)},
        }
    if mode == "json_object":
        return {"type": "json_object"}
    return None


def parse_answer(content: str, candidates: list[Candidate]) -> tuple[int, str, str]:
    """Validate the model's text as {mark, category, reason} against the candidates."""
    match = _OBJECT.search(content or "")
    if match is None:
        raise VlmFault("bad_json", f"no JSON object in the answer ({content[:80]!r})")
    try:
        data = json.loads(match.group(0))
    except json.JSONDecodeError as exc:
        raise VlmFault("bad_json", f"answer is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise VlmFault("bad_json", "answer is not a JSON object")
    mark = data.get("mark")
    if isinstance(mark, str) and mark.strip().isdigit():
        mark = int(mark.strip())
    if isinstance(mark, bool) or not isinstance(mark, int):
        raise VlmFault("bad_answer", f"'mark' must be an integer, got {mark!r}")
    by_mark = {c.mark: c for c in candidates}
    if mark not in by_mark:
        raise VlmFault("bad_mark", f"mark {mark} is not a candidate (marks {sorted(by_mark)})")
    category = data.get("category")
    if category != by_mark[mark].category:
        raise VlmFault("bad_answer", f"category {category!r} does not match mark {mark} ({by_mark[mark].category})")
    reason = data.get("reason", "")
    return mark, category, reason if isinstance(reason, str) else str(reason)


class VlmClient:
    """One endpoint; thread-safe (httpx.Client pools connections)."""

    def __init__(
        self,
        base_url: str,
        model: str,
        api_key: SecretStr | None = None,
        response_format: str = "auto",
        temperature: float = 0.0,
        max_tokens: int = 200,
        image_detail: str = "low",
    ):
        import httpx

        self.model = model
        self.mode = "json_schema" if response_format == "auto" else response_format
        self.auto = response_format == "auto"
        self.temperature, self.max_tokens, self.image_detail = temperature, max_tokens, image_detail
        headers = {"Content-Type": "application/json"}
        self._secrets: list[str] = []
        if api_key is not None and api_key.get_secret_value():
            headers["Authorization"] = f"Bearer {api_key.get_secret_value()}"
            key = api_key.get_secret_value()
            self._secrets = [key, json.dumps(key)[1:-1]]  # as sent, and as a JSON echo would escape it
        self._http = httpx.Client(base_url=base_url.rstrip("/") + "/", headers=headers)
        logging.getLogger("httpx").setLevel(logging.WARNING)  # one log line per cycle is ours, not one per request
        self._httpx = httpx

    def close(self) -> None:
        self._http.close()

    def body(self, prompt: Prompt, mode: str) -> dict[str, Any]:
        body: dict[str, Any] = {
            "model": self.model,
            "messages": prompt.messages(self.image_detail),
            "temperature": self.temperature,
            "max_tokens": self.max_tokens,
        }
        fmt = response_format_field(mode, prompt.marks)
        if fmt is not None:
            body["response_format"] = fmt
        return body

    def choose(self, prompt: Prompt, candidates: list[Candidate], deadline: float) -> VlmAnswer:
        """Ask for a mark; ``deadline`` is a time.monotonic() instant. Raises VlmFault (its text redacted)."""
        try:
            return self._choose(prompt, candidates, deadline)
        except VlmFault as fault:
            raise VlmFault(fault.kind, redact(fault.detail, self._secrets)) from None

    def _choose(self, prompt: Prompt, candidates: list[Candidate], deadline: float) -> VlmAnswer:
        start = time.monotonic()
        while True:
            try:
                content = self._exchange(self.body(prompt, self.mode), deadline)
                break
            except VlmFault as fault:
                if not (self.auto and fault.kind == "http_format" and self.mode != "none"):
                    raise (VlmFault("http", str(fault)) if fault.kind == "http_format" else fault) from None
                self.mode = FORMATS[FORMATS.index(self.mode) + 1]
                log.warning("server rejected the response format; stepping down to %s", self.mode)
        mark, category, reason = parse_answer(content, candidates)
        return VlmAnswer(mark, category, redact(reason, self._secrets), time.monotonic() - start, self.mode)

    def _exchange(self, body: dict[str, Any], deadline: float) -> str:
        """POST chat/completions and return the message content, within the deadline."""
        httpx = self._httpx
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise VlmFault("slow", "no time left in the budget")
        chunks = []
        try:
            with self._http.stream("POST", "chat/completions", json=body, timeout=httpx.Timeout(remaining)) as resp:
                for chunk in resp.iter_bytes():
                    chunks.append(chunk)
                    if time.monotonic() > deadline:
                        raise VlmFault("slow", "the answer was still arriving when the budget ran out")
                status = resp.status_code
        except httpx.TimeoutException as exc:
            raise VlmFault("timeout", f"no answer within {remaining:.2f} s ({type(exc).__name__})") from None
        except httpx.TransportError as exc:
            raise VlmFault("connect", f"{type(exc).__name__}: {exc}") from None
        raw = b"".join(chunks)
        if status >= 400:
            text = raw.decode("utf-8", "replace")[:200]
            kind = "http_format" if status == 400 and ("response_format" in text or "json_schema" in text) else "http"
            raise VlmFault(kind, f"HTTP {status}: {text}")
        return _content(raw)


def _content(raw: bytes) -> str:
    try:
        data = json.loads(raw)
        content = data["choices"][0]["message"]["content"]
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise VlmFault("bad_json", f"not a chat-completions response ({type(exc).__name__})") from None
    if isinstance(content, list):  # content parts
        content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
    if not isinstance(content, str):
        raise VlmFault("bad_json", "message content is not text")
    return content
