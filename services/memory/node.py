"""``rgs run memory``: keeps H_{t-1} from perception/scene and gaze/target; answers memory/history.

GET ``rgs/<robot>/memory/history?before=T;images=1`` returns the InteractionHistory for cycle T
(cycles below T; default: everything held) with the previous marked image when ``images=1``.
"""

from __future__ import annotations

import argparse
import logging

from services.memory.settings import Settings

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from common.cli import add_settings_arguments

    add_settings_arguments(parser, Settings, title="memory")
    parser.add_argument("--no-log", dest="log_path", action="store_const", const="", help="keep no log on disk")


def serve(node, settings: Settings, *, store=None):
    """Wire a MemoryStore (``store``, or one made from ``settings``) to a Node: two subscriptions
    and the history queryable; returns the store (close it when done)."""
    from common.messages import GazeTarget, SceneObservation
    from services.memory.store import MemoryStore, parse_query

    if store is None:
        store = MemoryStore(settings)

    def on_message(message, key: str) -> None:
        if store.add(message):
            log.debug("stored %s of cycle %d", message.kind, message.cycle)

    def answer(query):
        before, images = parse_query(str(query.parameters))
        return store.history(before, images)

    node.subscribe("scene", SceneObservation, on_message)
    node.subscribe("target", GazeTarget, on_message)
    node.queryable("history", answer)
    return store


def main(args: argparse.Namespace) -> int:
    from common.bus import open_node
    from common.cli import bus_config, settings_from_args
    from services.memory.store import MemoryStore

    settings = settings_from_args(Settings, "memory", args)
    if settings.log_path == "":
        settings = settings.model_copy(update={"log_path": None})
    store = MemoryStore(settings)  # reads the log back before the service joins the bus
    try:
        with open_node(bus_config(args), "memory") as node:
            serve(node, settings, store=store)
            log.info("memory up: k=%d, log=%s, resumed %d records", settings.k, settings.log_path, store.resumed)
            node.wait_until_stopped()
    finally:
        store.close()
    return 0
