"""The memory service on a real Zenoh router: scenes and targets in, history out."""

from __future__ import annotations

import importlib.util
import pathlib
import threading

from common.messages import GazeTarget, InteractionHistory, SceneObservation
from services.memory.node import serve
from services.memory.settings import Settings
from services.memory.store import MemoryStore, parse_query

_spec = importlib.util.spec_from_file_location("memory_helpers", pathlib.Path(__file__).with_name("helpers.py"))
H = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(H)


class Counting(MemoryStore):
    """A store that signals when n messages have reached it (kept or dropped as late: the scene
    and target streams are not ordered with respect to each other)."""

    def __init__(self, settings, n: int):
        super().__init__(settings)
        self.n, self.taken, self.done = n, 0, threading.Event()
        self._count_lock = threading.Lock()

    def add(self, message):
        ok = super().add(message)
        with self._count_lock:  # scene and target callbacks run on different Zenoh threads
            self.taken += 1
            if self.taken >= self.n:
                self.done.set()
        return ok


def test_parse_query():
    assert parse_query("images=1;before=12") == (12, True)
    assert parse_query("") == (None, False)
    assert parse_query("images=0") == (None, False)


def test_memory_service_over_zenoh(make_node, tmp_path):
    store = Counting(Settings(k=3, log_path=str(tmp_path / "h.log")), n=10)
    memory = make_node("memory")
    serve(memory, store.settings, store=store)
    client = make_node("tester")
    scenes = client.publisher("scene", SceneObservation)
    targets = client.publisher("target", GazeTarget)
    assert scenes.wait_for_subscribers(5) and targets.wait_for_subscribers(5)
    assert client.wait_for_queryable("history", 5)
    for c in range(5):
        scenes.put(H.scene(c, text=f"cycle {c} words"))
        targets.put(H.target(c))
    assert store.done.wait(10)

    hist = client.get("history", InteractionHistory, timeout_s=2.0)
    assert hist.last_cycle == 4 and [e.cycle for e in hist.entries] == [2, 3, 4]
    assert all(e.target_track == "t1" and e.transcript == f"cycle {e.cycle} words" for e in hist.entries)
    assert hist.previous_scene.image is None and hist.previous_target.cycle == 4
    with_images = client.get("history", InteractionHistory, timeout_s=2.0, parameters="images=1;before=4")
    assert with_images.last_cycle == 3 and with_images.previous_scene.image == b"\xff\xd8jpeg"
    store.close()
