"""What every command line shares: the bus flags, config layered from them, the error policy,
JSON output of messages, and the entry point of ``python -m services.<name>``.

A service module (``services/<name>/node.py``) exposes ``add_arguments(parser)`` and
``main(args) -> int``; ``run_service`` runs one from its own ``__main__`` without the
``rgs`` launcher.
"""

from __future__ import annotations

import argparse
import base64
import os
import sys
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

from common.config import BusConfig, load_settings, read_config_file
from common.errors import RgsError
from common.logging_setup import setup_logging


def bus_flags() -> argparse.ArgumentParser:
    """Parent parser with the flags every command takes (bus, config file, log level)."""
    parent = argparse.ArgumentParser(add_help=False)
    g = parent.add_argument_group("bus")
    g.add_argument("--robot", help="robot name: keys live under rgs/<robot>/ (default head)")
    g.add_argument("--connect", action="append", metavar="EP", help="Zenoh endpoint to connect to (repeatable)")
    g.add_argument("--listen", action="append", metavar="EP", help="Zenoh endpoint to listen on (repeatable)")
    g.add_argument("--mode", choices=["client", "peer", "router"], help="Zenoh session mode (default client)")
    g.add_argument("--config", metavar="FILE", help="YAML config file (default $RGS_CONFIG)")
    g.add_argument("--log-level", default=None, help="DEBUG, INFO, WARNING (default $RGS_LOG_LEVEL or INFO)")
    return parent


def file_config(args: argparse.Namespace) -> dict[str, Any]:
    """The config file named by --config or $RGS_CONFIG ({} if none)."""
    return read_config_file(getattr(args, "config", None))


def bus_config(args: argparse.Namespace, **overrides: Any) -> BusConfig:
    """BusConfig layered file → environment → flags (→ overrides)."""
    flags = {k: getattr(args, k, None) for k in ("robot", "connect", "listen", "mode")}
    flags.update(overrides)
    return load_settings(BusConfig, "bus", file_config(args), flags)


def forward_bus_flags(args: argparse.Namespace, endpoints: bool = True) -> list[str]:
    """The bus flags of ``args`` as a command line, to pass on to child processes."""
    out: list[str] = []
    for name in ("robot", "mode", "config", "log_level"):
        value = getattr(args, name, None)
        if value:
            out += [f"--{name.replace('_', '-')}", str(value)]
    for name in ("connect", "listen") if endpoints else ():
        for value in getattr(args, name, None) or []:
            out += [f"--{name}", value]
    return out


def json_default(value: Any, binary: bool = False) -> Any:
    """``json.dumps(default=...)`` for messages: bytes as base64 (``binary``) or their size."""
    if isinstance(value, (bytes, bytearray)):
        return base64.b64encode(value).decode() if binary else {"bytes": len(value)}
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def guarded(handler: Callable[[argparse.Namespace], int | None], args: argparse.Namespace, prog: str = "rgs") -> int:
    """Run a command: a typed error is one line on stderr and exit code 2, never a traceback."""
    try:
        return int(handler(args) or 0)
    except RgsError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`, which closed early
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def run_service(module: ModuleType, name: str, argv: Sequence[str] | None = None) -> int:
    """``python -m services.<name>``: parse the service's flags and run its ``main``."""
    parser = argparse.ArgumentParser(prog=f"python -m services.{name}", parents=[bus_flags()])
    module.add_arguments(parser)
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    return guarded(module.main, args, prog=name)
