"""``rgs run``-style recorder service (``python -m services.recorder``): every sample under
``rgs/<robot>/**`` into an MCAP file (``--out``), a live Foxglove WebSocket view (``--port``), or both.

It prints one JSON line when it is recording (``{"recording": ..., "port": ...}``) and one with
the counts when it stops (after ``--duration-s``, or on SIGINT/SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import logging

from services.recorder.settings import Settings

log = logging.getLogger(__name__)
SERVICE = "recorder"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from common.cli import add_settings_arguments

    add_settings_arguments(parser, Settings, title="recorder")


def serve(node, settings: Settings):
    """Start recording on an open Node with ``settings``' sinks; returns the Session (close it)."""
    from services.recorder.record import Session

    return Session(
        node,
        settings.out,
        settings.port,
        host=settings.host,
        robot_file=settings.robot_file,
        scene_hz=settings.scene_hz,
        info_timeout_s=settings.info_timeout_s,
        overwrite=settings.overwrite,
        compression=settings.compression,
    )


def run(settings: Settings, bus) -> dict:
    """Record until stopped or ``duration_s``; the counts."""
    from common.bus import open_node

    with open_node(bus, SERVICE) as node:
        session = serve(node, settings)
        try:
            print(json.dumps({"recording": settings.out, "robot": bus.robot, "port": session.port}), flush=True)
            node.wait_until_stopped(settings.duration_s or None)
        finally:
            summary = session.close()
    return summary


def main(args: argparse.Namespace) -> int:
    from common.cli import bus_config, settings_from_args

    settings = settings_from_args(Settings, SERVICE, args)
    summary = run(settings, bus_config(args))
    print(json.dumps({k: v for k, v in summary.items() if k != "per_key"} | {"keys": summary["per_key"]}), flush=True)
    return 0
