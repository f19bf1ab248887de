"""The perception service (``rgs run perception``): sensor/* in, one perception/scene per cycle out.

Zenoh callbacks only queue what arrives; one worker thread owns the models and the
CycleBuilder, so no model is ever called from two threads. The worker converts its
monotonic clock to sensor time from the stamps of arriving frames, and closes a window on
time even when frames stop. sensor/info (CameraInfo) is fetched with retries on its own
thread; until it answers, the robot model's camera is used.
"""

from __future__ import annotations

import argparse
import logging
import queue
import threading
import time
from typing import Any

from common.bus import Node, open_node
from common.messages import AudioChunk, CameraInfo, ColorFrame, DepthFrame, SceneObservation
from services.perception.settings import Settings

log = logging.getLogger(__name__)
SERVICE = "perception"


class PerceptionService:
    """Wires a CycleBuilder to the bus (see module doc)."""

    def __init__(self, node: Node, builder: Any, settings: Any, queue_size: int = 256):
        self.node = node
        self.builder = builder
        self.settings = settings
        self.inbox: queue.Queue = queue.Queue(maxsize=queue_size)
        self.publisher = node.publisher("scene", SceneObservation)
        self._offset_ns: int | None = None  # sensor stamp minus local monotonic clock
        self._dropped = 0
        self._threads: list[threading.Thread] = []
        self.published = 0
        self.handled = 0  # inputs the worker has processed
        self._progress = threading.Condition()

    # ------------------------------------------------------------------ bus side (Zenoh threads)
    def start(self) -> None:
        for topic, kind in (("color", ColorFrame), ("depth", DepthFrame), ("audio", AudioChunk)):
            self.node.subscribe(topic, kind, self._enqueue)
        for target, name in ((self._fetch_info, "perception-info"), (self._work, "perception-cycle")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)

    def _enqueue(self, message: Any, key: str) -> None:
        try:
            self.inbox.put_nowait((message, time.monotonic_ns()))
        except queue.Full:
            self._dropped += 1
            if self._dropped % 50 == 1:
                log.warning("perception is behind: dropped %d inputs so far (latest from %s)", self._dropped, key)

    def _fetch_info(self) -> None:
        tries = 0
        while not self.node.stopped:
            info = self.node.get("info", CameraInfo, timeout_s=self.settings.info_timeout_s)
            if info is not None:
                self.inbox.put((info, time.monotonic_ns()))
                return
            tries += 1
            level = logging.INFO if tries % 30 == 1 else logging.DEBUG
            log.log(
                level, "sensor/info did not answer (%d tries); retrying every %.1f s", tries, self.settings.info_retry_s
            )
            self.node.wait_until_stopped(self.settings.info_retry_s)

    # ------------------------------------------------------------------ worker side
    def _work(self) -> None:
        while not self.node.stopped:
            try:
                message, arrived_ns = self.inbox.get(timeout=self._wait_s())
            except queue.Empty:
                message = None
            try:
                if message is not None:
                    self._handle(message, arrived_ns)
                if self._offset_ns is not None:
                    self._publish(self.builder.tick(time.monotonic_ns() + self._offset_ns))
            except Exception:  # the cycle goes on whatever one input does
                log.exception(
                    "perception failed on %s; input dropped",
                    type(message).__name__ if message is not None else "a tick",
                )
            if message is not None:
                with self._progress:
                    self.handled += 1
                    self._progress.notify_all()

    def wait_handled(self, count: int, timeout_s: float = 5.0) -> bool:
        """Block until the worker has processed ``count`` inputs in all (event-driven)."""
        with self._progress:
            return self._progress.wait_for(lambda: self.handled >= count, timeout_s)

    def _wait_s(self) -> float:
        deadline = self.builder.deadline_ns()
        if deadline is None or self._offset_ns is None:
            return 0.1
        return min(0.1, max(0.0, (deadline - self._offset_ns - time.monotonic_ns()) / 1e9))

    def _handle(self, message: Any, arrived_ns: int) -> None:
        if isinstance(message, ColorFrame):
            self._offset_ns = message.stamp_ns - arrived_ns
            self._publish(self.builder.add_color(message))
        elif isinstance(message, DepthFrame):
            self._publish(self.builder.add_depth(message))
        elif isinstance(message, AudioChunk):
            self.builder.add_audio(message)
        elif isinstance(message, CameraInfo):
            self.builder.set_camera(message)

    def _publish(self, scenes: list[SceneObservation]) -> None:
        for scene in scenes:
            self.publisher.put(scene)
            self.published += 1

    def join(self, timeout_s: float = 5.0) -> None:
        for thread in self._threads:
            thread.join(timeout_s)


# --------------------------------------------------------------------------- rgs run perception


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from common.cli import add_settings_arguments
    from services.perception.models import pipeline

    def role(registry: dict) -> list[str]:
        return sorted(set(registry) | {"none"})

    choices = {
        "models.faces": sorted(pipeline.FACE_DETECTORS),
        "models.landmarks": role(pipeline.LANDMARK_MODELS),
        "models.pose": role(pipeline.POSE_MODELS),
        "models.hands": role(pipeline.HAND_MODELS),
        "models.masks": role(pipeline.SEGMENTERS),
        "models.objects": role(pipeline.OBJECT_DETECTORS),
    }
    add_settings_arguments(parser, Settings, title="perception", choices=choices)


def serve(node: Node, settings: Settings, *, builder: Any = None) -> PerceptionService:
    """Wire a CycleBuilder (``builder``, or one made from ``settings``) to an open Node and start
    the worker; returns the PerceptionService (``join`` it, then close the builder, once the node stops)."""
    if builder is None:
        from services.perception.cycle import CycleBuilder

        builder = CycleBuilder(settings)
    service = PerceptionService(node, builder, settings)
    service.start()
    return service


def main(args: argparse.Namespace) -> int:
    from common.cli import bus_config, settings_from_args
    from services.perception.cycle import CycleBuilder

    settings = settings_from_args(Settings, SERVICE, args)
    builder = CycleBuilder(settings)
    log.info("loading perception models")
    builder.pipeline.warm_up()
    builder.speech.warm_up()
    with open_node(bus_config(args), SERVICE) as node:
        service = serve(node, settings, builder=builder)
        log.info("perception running: cycle %.2f s, people models at %.1f Hz", settings.cycle_s, settings.sample_hz)
        node.wait_until_stopped()
        service.join()
    builder.close()
    return 0
