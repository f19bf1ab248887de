"""``rgs memory dump|get``: read a memory log, or ask a running memory service for its history."""

from __future__ import annotations

import argparse
import json
import sys


def register(cli) -> None:
    p = cli.add("memory", "inspect the interaction memory: 'dump' a log file or 'get' it from the service", cmd_memory)
    p.add_argument("action", choices=["dump", "get"], help="dump: print a log file; get: GET memory/history")
    p.add_argument("--log", help="log file to dump (default: the memory settings' log_path)")
    p.add_argument("--before", type=int, help="get: the history for this cycle (cycles below it)")
    p.add_argument("--images", action="store_true", help="get: include the previous marked image")
    p.add_argument("--timeout", type=float, default=1.0, help="get: seconds to wait for the answer")


def cmd_memory(args: argparse.Namespace) -> int:
    from common.cli import json_default
    from common.messages import to_plain

    if args.action == "dump":
        replay = _dump(args)
        for message in replay.messages:
            print(json.dumps(to_plain(message), default=lambda v: json_default(v, False)))
        if replay.skipped:
            ranges = [{"offset": o, "bytes": n} for o, n in replay.skipped]
            print(json.dumps({"skipped": len(ranges), "ranges": ranges}), file=sys.stderr)
        return 0
    history = _get(args)
    if history is None:
        print(json.dumps({"error": "no memory service answered"}))
        return 1
    print(json.dumps(to_plain(history), default=lambda v: json_default(v, False), indent=2))
    return 0


def _dump(args: argparse.Namespace):
    from common.cli import file_config
    from common.config import load_settings
    from common.errors import ConfigError
    from services.memory.settings import Settings as MemorySettings
    from services.memory.store import dump_log

    path = args.log or load_settings(MemorySettings, "memory", file_config(args), {}).log_path
    if not path:
        raise ConfigError("memory.log_path: no log file configured; pass --log FILE")
    return dump_log(path)


def _get(args: argparse.Namespace):
    from common.bus import open_node
    from common.cli import bus_config
    from common.messages import InteractionHistory

    params = ";".join(
        p for p in (f"before={args.before}" if args.before is not None else "", "images=1" if args.images else "") if p
    )
    with open_node(bus_config(args), "memory-cli") as node:
        return node.get("history", InteractionHistory, timeout_s=args.timeout, parameters=params)
