"""``rgs run reasoner``: perception/scene (+ memory/history) -> gaze/target, once per cycle.

The Zenoh callback only drops the scene into a mailbox (``Mailbox``: scenes are reasoned about
in order, but one that waited a cycle while a newer one came is skipped and counted, so a slow
VLM never works off a backlog); a worker thread fetches the
history with a short timeout (going on without it) when the reasoner uses it (every cycle with a
VLM; with the rules only the first, for their warm start), reasons and publishes.

Between cycles the reflex layer (``reflex.py``, on by default: ``reasoner.reflex``) turns
perception/tracks into orienting targets (source ``reflex``) on salient onsets and, while the
target is a person who moves, into pursuit targets (source ``pursuit``), on the same gaze/target;
each cycle decision is handed to it, so the cycle supersedes a reflex.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import deque
from collections.abc import Callable

from services.reasoner.settings import Settings

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from common.cli import add_settings_arguments

    add_settings_arguments(parser, Settings, title="reasoner")


class Mailbox:
    """Scenes waiting for the worker, oldest first: ``take`` gives the oldest, except that one
    that has waited ``stale_s`` while a newer one is in is skipped (counted) — a backlog behind a
    slow VLM is not worked off, but two scenes that come together (perception catching up after
    a stall) are both reasoned about, in order. At most ``keep`` wait; the oldest is dropped."""

    def __init__(self, stale_s: float = 1.5, keep: int = 4) -> None:
        self._cond = threading.Condition()
        self._items: deque[tuple[float, object]] = deque()
        self.stale_s, self.keep = stale_s, keep
        self.skipped = 0

    def put(self, item, at: float | None = None) -> None:
        with self._cond:
            if len(self._items) >= self.keep:
                self._items.popleft()
                self.skipped += 1
            self._items.append((time.monotonic() if at is None else at, item))
            self._cond.notify()

    def take(self, stopped: Callable[[], bool], poll_s: float = 0.2):
        with self._cond:
            while not self._items and not stopped():
                self._cond.wait(poll_s)
            now = time.monotonic()
            while len(self._items) > 1 and now - self._items[0][0] >= self.stale_s:
                self._items.popleft()
                self.skipped += 1
            return self._items.popleft()[1] if self._items else None


def serve(node, settings: Settings, *, reasoner=None) -> threading.Thread:
    """Wire a Reasoner (``reasoner``, or one made from ``settings`` and closed when the node stops)
    to a Node; returns the worker thread (it ends when the node stops)."""
    from common.messages import GazeTarget, InteractionHistory, PeopleTracks, SceneObservation
    from common.trust import InboundGate, InboundSettings
    from services.reasoner.core import Reasoner
    from services.reasoner.reflex import Reflex

    own = reasoner is None
    if reasoner is None:
        reasoner = Reasoner(settings)
    history_timeout_s = settings.history_timeout_s
    box = Mailbox(stale_s=settings.cycle_s)
    pub = node.publisher("target", GazeTarget)
    # a target is owed for every scene: within the VLM's budget, a cycle and a margin
    node.health.expect_output("target", within_s=settings.budget_s + 1.5 + 2.0, inputs=("scene",))
    scenes = InboundGate(
        "scene",
        InboundSettings(
            max_stamp_ahead_s=settings.max_stamp_ahead_s,
            max_stamp_age_s=settings.max_stamp_age_s,
            max_cycle_jump=settings.max_cycle_jump,
        ),
    )

    def on_scene(scene: SceneObservation, key: str) -> None:
        if scenes.check(scene.stamp_ns, scene.cycle) is None:  # refusals are logged (rate-limited) and counted
            arrived = time.monotonic()
            box.put((scene, arrived), at=arrived)
        else:
            reasoner.stats["refused_scenes"] += 1

    node.subscribe("scene", SceneObservation, on_scene)
    reflex = Reflex(settings.reflex)
    publish_lock = threading.Lock()  # a cycle decision and a reflex are handed over in one order

    def on_tracks(tracks: PeopleTracks, key: str) -> None:
        try:
            with publish_lock:
                for target in reflex.on_tracks(tracks):
                    pub.put(target)
                    if target.source == "reflex":
                        log.info("reflex -> %s: %s", target.track_id, target.reason)
        except Exception:  # one bad tracks message never stops the service
            log.exception("reflex failed on the tracks of frame %d; dropped", tracks.frame_index)

    if settings.reflex.enabled or settings.reflex.pursuit:
        node.subscribe("tracks", PeopleTracks, on_tracks)

    def cycle(scene: SceneObservation, arrived: float) -> None:
        history = None
        if reasoner.wants_history():
            reasoner.stats["history_queries"] += 1
            history = node.get(
                "history", InteractionHistory, timeout_s=history_timeout_s, parameters=f"before={scene.cycle}"
            )
            if history is None:
                reasoner.stats["no_history"] += 1
        target = reasoner.reason(scene, history, started=arrived)
        with publish_lock:
            pub.put(target)
            reflex.on_decision(target)
        log.info(
            "cycle %d -> %s (%s, %s) %.0f ms: %s",
            scene.cycle,
            target.mark,
            target.source,
            target.regularity,
            1000 * target.latency_s,
            target.reason,
        )

    def work() -> None:
        while not node.stopped:
            item = box.take(lambda: node.stopped)
            if item is None:
                continue
            try:
                cycle(*item)
            except Exception:  # the service goes on with the next scene
                log.exception("reasoning failed for cycle %d", item[0].cycle)
        if own:
            reasoner.close()

    thread = threading.Thread(target=work, name="reasoner", daemon=True)
    thread.reflex = reflex  # type: ignore[attr-defined]  # its state and counts, for tools and tests
    thread.start()
    return thread


def main(args: argparse.Namespace) -> int:
    from common.bus import open_node
    from common.cli import bus_config, settings_from_args
    from services.reasoner.core import Reasoner

    settings = settings_from_args(Settings, "reasoner", args)
    reasoner = Reasoner(settings)  # a bad VLM configuration fails before the service joins the bus
    try:
        with open_node(bus_config(args), "reasoner") as node:
            thread = serve(node, reasoner.settings, reasoner=reasoner)
            log.info("reasoner up (%s)", "VLM " + str(reasoner.settings.model) if reasoner.client else "rules")
            node.wait_until_stopped()
            thread.join(timeout=2.0)
            log.info("reflex stats: %s", dict(thread.reflex.stats))  # type: ignore[attr-defined]
    finally:
        reasoner.close()
        log.info("reasoner stats: %s", dict(reasoner.stats))
    return 0
