"""The real VLM client against a real HTTP double of the chat-completions protocol."""

from __future__ import annotations

import json
import logging
import socket
import threading

import pytest

from common.scenario import parse_scenario
from services.reasoner.core import Reasoner
from services.reasoner.settings import Settings as ReasonerSettings
from services.reasoner.vlm_double import ChatServer, Reply, user_text
from simulation.observations import NoiseConfig, simulate

SCENARIO = parse_scenario(
    {
        "name": "vlm-check",
        "cycles": 3,
        "people": [{"id": "alice", "head": [1.2, 0.3, 0.1]}],
        "objects": [{"id": "cup", "label": "red cup", "position": [0.6, -0.1, -0.2]}],
        "events": [{"cycle": 0, "actor": "alice", "action": "speak", "text": "look at the red cup"}],
    }
)
SECRET = "sk-test-0123456789-secret"


@pytest.fixture
def scene():
    return simulate(SCENARIO, NoiseConfig.preset("none"), seed=0, render=True)[0].scene


def mark_of(scene, label):
    return next(c for c in scene.candidates if c.label == label).mark


def answer(mark, category="object", reason="the cup was named"):
    return Reply(content=json.dumps({"mark": mark, "category": category, "reason": reason}))


def reasoner(server, **kw) -> Reasoner:
    settings = dict(backend="vlm", base_url=server.base_url, model="test-vlm", api_key=SECRET, budget_s=0.5)
    settings.update(kw)
    return Reasoner(ReasonerSettings(**settings))


def test_good_answer_is_used_and_the_request_speaks_the_protocol(scene, caplog):
    caplog.set_level(logging.DEBUG)
    cup = mark_of(scene, "red cup")
    with ChatServer(lambda body: answer(cup)) as server:
        r = reasoner(server, response_format="json_schema")
        target = r.reason(scene)
        r.close()
    assert (target.source, target.mark, target.label) == ("vlm", cup, "red cup")
    cand = scene.candidate(cup)
    assert target.point_3d == cand.point_3d and target.box == cand.box and "named" in target.reason
    req = server.requests[0]
    assert req.path == "/v1/chat/completions" and req.headers["Authorization"] == f"Bearer {SECRET}"
    body = req.body
    assert body["model"] == "test-vlm"
    schema = body["response_format"]["json_schema"]["schema"]
    assert schema["properties"]["mark"]["enum"] == sorted(c.mark for c in scene.candidates)
    images = [p for p in body["messages"][1]["content"] if p["type"] == "image_url"]
    assert images[0]["image_url"]["url"].startswith("data:image/jpeg;base64,")
    assert scene.description in user_text(body)
    assert SECRET not in caplog.text


def test_people_get_the_face_box_centre(scene):
    alice = next(c for c in scene.candidates if c.label == "alice")
    with ChatServer(lambda body: answer(alice.mark, "person")) as server:
        r = reasoner(server)
        target = r.reason(scene)
        r.close()
    x0, y0, x1, y1 = alice.face_box
    assert target.source == "vlm" and target.point_2d == ((x0 + x1) / 2, (y0 + y1) / 2)


FAULTS = {
    "bad_json": lambda s: Reply(content="I would look at the cup."),
    "truncated": lambda s: Reply(content='{"mark": 1, "categ'),
    "bad_mark": lambda s: answer(99),
    "bad_category": lambda s: answer(mark_of(s, "alice"), "object"),
    "mark_not_int": lambda s: Reply(content='{"mark": "the cup", "category": "object", "reason": "x"}'),
    "http_500": lambda s: Reply(500, raw=b'{"error": {"message": "overloaded"}}'),
    "http_401": lambda s: Reply(401, raw=b'{"error": {"message": "bad key"}}'),
    "not_completions": lambda s: Reply(raw=b'{"hello": "world"}'),
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_every_bad_answer_falls_back_to_rules(scene, fault, caplog):
    with ChatServer(lambda body: FAULTS[fault](scene)) as server:
        r = reasoner(server)
        target = r.reason(scene)
        stats = dict(r.stats)
        r.close()
    assert target.source == "rules" and target.mark in {c.mark for c in scene.candidates}
    assert stats["fallback"] == 1 and stats.get("vlm", 0) == 0
    assert "falling back" in caplog.text and SECRET not in caplog.text


def test_connection_refused_falls_back(scene):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again when the block ends: nobody listens there
    r = Reasoner(ReasonerSettings(backend="vlm", base_url=f"http://127.0.0.1:{port}/v1", model="m", budget_s=0.5))
    target = r.reason(scene)
    assert target.source == "rules" and r.stats["fallback_connect"] == 1
    r.close()


@pytest.mark.parametrize("style", ["delay", "trickle"])
def test_a_slow_server_is_abandoned_when_the_budget_runs_out(scene, style):
    release = threading.Event()

    def policy(body):
        if style == "delay":
            release.wait(10)  # answers only after the test has its target
            return answer(mark_of(scene, "red cup"))
        return Reply(
            content=json.dumps({"mark": mark_of(scene, "red cup"), "category": "object", "reason": "x" * 400}),
            trickle_s=0.02,
        )

    with ChatServer(policy) as server:
        r = reasoner(server, budget_s=0.3)
        target = r.reason(scene)
        answered_before = release.is_set()
        release.set()
        stats = dict(r.stats)
        r.close()
    assert not answered_before  # the reasoner did not wait for the late answer
    assert target.source == "rules" and stats["fallback"] == 1
    assert stats.get("fallback_slow", 0) + stats.get("fallback_timeout", 0) == 1


def test_auto_format_steps_down_when_the_server_rejects_json_schema(scene):
    cup = mark_of(scene, "red cup")

    def policy(body):
        fmt = body.get("response_format", {}).get("type")
        if fmt == "json_schema":
            return Reply(400, raw=b'{"error": {"message": "response_format json_schema is not supported"}}')
        return answer(cup)

    with ChatServer(policy) as server:
        r = reasoner(server, response_format="auto")
        first, second = r.reason(scene), r.reason(scene)
        r.close()
    assert first.source == second.source == "vlm"
    kinds = [req.body.get("response_format", {}).get("type") for req in server.requests]
    assert kinds == ["json_schema", "json_object", "json_object"]


def test_preset_and_key_from_the_environment(monkeypatch, scene):
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    s = ReasonerSettings(preset="openai").resolved()
    assert s.base_url == "https://api.openai.com/v1" and s.api_key.get_secret_value() == SECRET
    assert SECRET not in repr(s) and SECRET not in s.model_dump_json()
    with ChatServer(lambda body: answer(mark_of(scene, "red cup"))) as server:
        r = Reasoner(ReasonerSettings(preset="vllm", base_url=server.base_url, api_key_env="OPENAI_API_KEY"))
        assert r.reason(scene).source == "vlm"
        r.close()
    assert server.requests[0].headers["Authorization"] == f"Bearer {SECRET}"
    assert server.requests[0].body["model"] == "Qwen/Qwen2.5-VL-7B-Instruct"


def test_no_endpoint_means_rules(scene):
    r = Reasoner(ReasonerSettings())
    assert r.client is None and r.reason(scene).source == "rules"
