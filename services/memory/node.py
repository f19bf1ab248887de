"""``rgs run memory``: keeps H_{t-1} from perception/scene and gaze/target; answers memory/history.

GET ``rgs/<robot>/memory/history?before=T;images=1`` returns the InteractionHistory for cycle T
(cycles below T; default: everything held) with the previous marked image when ``images=1``.
"""

from __future__ import annotations

import argparse
import logging

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--k", type=int, help="cycles of history (default 10)")
    parser.add_argument("--log-path", help="append-only log file (default out/memory/history.log)")
    parser.add_argument("--no-log", dest="log_path", action="store_const", const="", help="keep no log on disk")


def main(args: argparse.Namespace) -> int:
    from common.bus import open_node
    from common.cli import bus_config, file_config
    from common.config import load_settings
    from services.memory.store import MemorySettings, MemoryStore

    settings = load_settings(MemorySettings, "memory", file_config(args), vars(args))
    if settings.log_path == "":
        settings = settings.model_copy(update={"log_path": None})
    store = MemoryStore(settings)
    try:
        with open_node(bus_config(args), "memory") as node:
            serve(node, store)
            log.info("memory up: k=%d, log=%s, resumed %d records", settings.k, settings.log_path, store.resumed)
            node.wait_until_stopped()
    finally:
        store.close()
    return 0


def serve(node, store) -> None:
    """Wire a MemoryStore to a Node: two subscriptions and the history queryable."""
    from common.messages import GazeTarget, SceneObservation
    from services.memory.store import parse_query

    def on_message(message, key: str) -> None:
        if store.add(message):
            log.debug("stored %s of cycle %d", message.kind, message.cycle)

    def answer(query):
        before, images = parse_query(str(query.parameters))
        return store.history(before, images)

    node.subscribe("scene", SceneObservation, on_message)
    node.subscribe("target", GazeTarget, on_message)
    node.queryable("history", answer)
