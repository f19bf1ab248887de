"""The whole loop through a real Zenoh router: scenes in, memory, reasoner, targets out."""

from __future__ import annotations

import queue
import time

from common.messages import GazeTarget, InteractionHistory, SceneObservation, now_ns
from common.scenario import load_suite
from services.memory.node import serve as serve_memory
from services.memory.settings import Settings as MemorySettings
from services.memory.store import MemoryStore
from services.reasoner.core import Reasoner
from services.reasoner.evaluate import SUITE
from services.reasoner.node import Mailbox
from services.reasoner.node import serve as serve_reasoner
from services.reasoner.settings import Settings as ReasonerSettings
from simulation.observations import NoiseConfig, simulate


def run_loop(make_node, with_memory: bool):
    scenario = load_suite(SUITE / "H2")[0]
    cycles = simulate(scenario, NoiseConfig.preset("none"), seed=0)
    store = MemoryStore(MemorySettings(k=10, log_path=None))
    if with_memory:
        serve_memory(make_node("memory"), store.settings, store=store)
    reasoner = Reasoner(ReasonerSettings(backend="rules", history_timeout_s=0.5 if with_memory else 0.05))
    serve_reasoner(make_node("reasoner"), reasoner.settings, reasoner=reasoner)
    tester = make_node("tester")
    got: queue.Queue[GazeTarget] = queue.Queue()
    tester.subscribe("target", GazeTarget, lambda msg, key: got.put(msg))
    scenes = tester.publisher("scene", SceneObservation)
    assert scenes.wait_for_subscribers(5)
    if with_memory:
        assert tester.wait_for_queryable("history", 5)
    targets = []
    for sim in cycles:  # one scene per cycle, the next once its target arrived
        scenes.put(sim.scene.model_copy(update={"stamp_ns": now_ns()}))  # published now, as perception does
        targets.append(got.get(timeout=10))
    return scenario, cycles, targets, reasoner, tester


def test_loop_with_memory(make_node):
    scenario, cycles, targets, reasoner, tester = run_loop(make_node, with_memory=True)
    assert [t.cycle for t in targets] == [s.scene.cycle for s in cycles]
    assert reasoner.stats["no_history"] == 0
    assert reasoner.stats["history_queries"] == 1  # the rules' warm start; later cycles keep their own state
    for sim, target in zip(cycles, targets):
        cand = sim.scene.candidate(target.mark)
        assert target.track_id == cand.track_id and target.point_3d == cand.point_3d and target.box == cand.box
        if cand.category == "person":
            x0, y0, x1, y1 = cand.face_box
            assert target.point_2d == ((x0 + x1) / 2, (y0 + y1) / 2)
        assert target.source == "rules" and target.reason
    t0 = scenario.expect.t0
    assert any(cycles[t].truth[targets[t].track_id] == scenario.expect.target for t in (t0 + 1, t0 + 2))
    history = tester.get("history", InteractionHistory, timeout_s=2.0)
    assert history.last_cycle == cycles[-1].scene.cycle  # memory saw the scenes and the targets
    assert history.entries[-1].target_track == targets[-1].track_id


def test_loop_goes_on_without_memory(make_node):
    _, cycles, targets, reasoner, _ = run_loop(make_node, with_memory=False)
    assert len(targets) == len(cycles) and reasoner.stats["no_history"] == reasoner.stats["history_queries"] == 1


def test_mailbox_gives_scenes_that_come_together_in_order():
    box = Mailbox(stale_s=1.5)
    box.put(1)
    box.put(2)  # perception catching up after a stall: two scenes at once
    assert box.take(lambda: False) == 1 and box.take(lambda: False) == 2 and box.skipped == 0
    assert box.take(lambda: True) is None


def test_mailbox_skips_a_scene_that_waited_a_cycle_while_a_newer_one_came():
    box = Mailbox(stale_s=1.5)
    now = time.monotonic()
    box.put(1, at=now - 3.0)  # behind a slow VLM
    box.put(2, at=now - 1.6)
    box.put(3, at=now - 0.1)
    assert box.take(lambda: False) == 3 and box.skipped == 2
    box.put(4, at=now - 5.0)  # stale, but nothing newer: still reasoned about
    assert box.take(lambda: False) == 4 and box.skipped == 2


def test_mailbox_holds_at_most_keep_scenes():
    box = Mailbox(stale_s=10.0, keep=2)
    for item in (1, 2, 3):
        box.put(item)
    assert box.take(lambda: False) == 2 and box.skipped == 1
