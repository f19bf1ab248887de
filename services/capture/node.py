"""``rgs run capture``: the capture node (camera + microphone, a recording, or a scenario).

``serve`` opens the sources, answers sensor/info and runs the capture on its own thread,
which stops the node when the source ends; ``main`` waits for that (or a signal).
"""

from __future__ import annotations

import argparse
import logging
import threading
from typing import Any

from services.capture.settings import Settings

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from common.cli import add_settings_arguments
    from services.capture.sources import AUDIO_SOURCES, SOURCES

    g = add_settings_arguments(
        parser, Settings, title="capture", choices={"source": sorted(SOURCES), "audio": sorted(AUDIO_SOURCES)}
    )
    g.add_argument(
        "--shared-memory",
        dest="shared_memory",
        action="store_true",
        default=None,
        help="send frames from Zenoh shared memory (peers on this host; sets bus.shared_memory)",
    )


def make_sources(settings: Settings) -> tuple[Any, Any]:
    """(frame source, audio source or None) named by the settings; ConfigError for unknown names."""
    from services.capture.sources import make_audio, make_source

    frames = make_source(settings)
    return frames, make_audio(settings, frames)


class Running:
    """The capture loop on its thread; ``result()`` waits for it and re-raises what ended it."""

    def __init__(self, capture: Any, run: Any):
        self.capture = capture
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, args=(run,), name="capture", daemon=True)
        self.thread.start()

    def _run(self, run: Any) -> None:
        try:
            run()
        except BaseException as exc:  # handed to result()
            self.error = exc

    def result(self) -> dict[str, int]:
        self.thread.join()
        if self.error is not None:
            raise self.error
        return self.capture.counts


def serve(node, settings: Settings, *, sources: tuple[Any, Any] | None = None, shared_memory: bool = False) -> Running:
    """Open the sources (``sources``, or those the settings name) on an open Node, answer
    sensor/info and publish on a thread until the source ends (then the node stops) or the
    node is stopped; returns the Running capture."""
    from common.messages import now_ns
    from services.capture.core import BusSink, Capture

    frames, audio = sources if sources is not None else make_sources(settings)
    stop = threading.Event()
    threading.Thread(target=lambda: (node.wait_until_stopped(), stop.set()), daemon=True).start()
    capture = Capture(settings, frames, audio, None)
    info = capture.open()
    node.queryable("info", lambda query: info.model_copy(update={"stamp_ns": now_ns()}))
    topics = ("color",) + (("depth",) if info.has_depth else ()) + (("audio",) if audio is not None else ())
    sink = BusSink(node, shared_memory, settings.shm_pool_mb, topics)
    capture.sink = sink
    if settings.realtime and hasattr(node, "health"):  # frames are owed once per frame period
        node.health.expect_output("color", within_s=max(2.0, 10.0 / settings.fps), inputs=())
    log.info(
        "capture: %s %dx%d (depth %s), audio %s, %s",
        info.source,
        info.width,
        info.height,
        "yes" if info.has_depth else "missing",
        audio.name if audio else "none",
        "real time" if settings.realtime else "as fast as possible",
    )

    def run() -> None:
        try:
            sink.wait_for_subscribers(settings.wait_subscribers_s)
            capture.run(stop)
        finally:
            capture.close()
            sink.close()
            node.stop()

    return Running(capture, run)


def run_capture(
    bus: Any, settings: Settings, stop: threading.Event | None = None, session: Any = None
) -> dict[str, int]:
    """Run the capture service until the source ends, ``stop`` is set or a signal arrives; its counts."""
    from common.bus import open_node

    with open_node(bus, "capture", session=session) as node:
        running = serve(node, settings, shared_memory=bus.shared_memory)
        if stop is not None:
            threading.Thread(target=lambda: (stop.wait(), node.stop()), daemon=True).start()
        node.wait_until_stopped()
        return running.result()


def main(args: argparse.Namespace) -> int:
    from common.bus import open_node
    from common.cli import bus_config, settings_from_args

    overrides = {"shared_memory": True} if getattr(args, "shared_memory", None) else {}
    bus = bus_config(args, **overrides)
    settings = settings_from_args(Settings, "capture", args)
    sources = make_sources(settings)  # unknown source names fail before the node joins the bus
    with open_node(bus, "capture") as node:
        running = serve(node, settings, sources=sources, shared_memory=bus.shared_memory)
        node.wait_until_stopped()
        running.result()
    return 0
