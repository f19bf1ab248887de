"""The ``rgs`` command line: bus tools (router, run, up, status, echo, schema) plus the
commands each service package registers (train, eval, bench, dataset, sample, plot, ...).

Every command accepts the bus flags ``--robot --connect --listen --mode --config``.
A service package adds commands in its ``cli.py`` through ``register(cli)``; services run
with ``rgs run <service>`` are listed in SERVICES as ``module`` paths exposing
``add_arguments(parser)`` and ``main(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

from common.cli import bus_config, bus_flags, forward_bus_flags, guarded, json_default
from common.config import DEFAULT_ENDPOINT, BusConfig
from common.errors import RgsError
from common.logging_setup import setup_logging
from common.process import configure_process, start_child, stop_all

log = logging.getLogger("rgs")

GROUPS = {
    "train": "train a model",
    "eval": "evaluate a model or a reasoner",
    "bench": "measure performance (writes a JSON file)",
    "dataset": "generate or import data sets",
    "sample": "sample from a trained model",
    "plot": "draw figures",
}
PLUGINS = (
    "services.perception.cli",
    "services.memory.cli",
    "services.reasoner.cli",
    "services.motion.cli",
    "services.actuator.cli",
    "services.recorder.cli",
    "services.demo",
    "services.system_eval",
    "services.behaviour_eval",
    "services.system_bench",
)
SERVICES: dict[str, str] = {
    "capture": "services.capture.node",
    "perception": "services.perception.node",
    "memory": "services.memory.node",
    "reasoner": "services.reasoner.node",
    "motion": "services.motion.node",
    "actuator": "services.actuator.node",
}
PROFILES: dict[str, list[str]] = {
    "local": ["router", "capture", "perception", "memory", "reasoner", "motion", "actuator"],
    "board": ["router", "capture", "actuator"],
    "pc": ["pc-router", "perception", "memory", "reasoner", "motion"],
}
# a profile's routers: "router" is the robot's own (the board's, or the one of a single machine);
# "pc-router" joins it from the PC (as the file's bus.connect, user and password say), so that
# traffic between the PC's services stays on the PC and only what the other side reads crosses
# the link; the PC's services dial it on loopback with the same user and password
ROUTERS = ("router", "pc-router")
Handler = Callable[[argparse.Namespace], int]


# --------------------------------------------------------------------------- shared flags


class Cli:
    """What a plugin sees: ``add(name, help, handler, group=None)`` returns its parser."""

    def __init__(self, root: argparse._SubParsersAction, groups: dict[str, argparse._SubParsersAction]):
        self._root = root
        self._groups = groups
        self.bus_flags = bus_flags()  # parent parser of every command

    def add(self, name: str, help: str, handler: Handler, group: str | None = None) -> argparse.ArgumentParser:
        where = self._groups[group] if group else self._root
        parser = where.add_parser(name, help=help, description=help, parents=[self.bus_flags])
        parser.set_defaults(func=handler)
        return parser


# --------------------------------------------------------------------------- core commands


def cmd_router(args: argparse.Namespace) -> int:
    from common.bus import open_node

    listen = args.listen or [DEFAULT_ENDPOINT]
    bus = bus_config(args, mode="router", listen=listen, connect=args.connect or [], zenoh_config=args.zenoh_config)
    with (
        _own_user_accepted(bus) if args.accept_own_user else nullcontext(bus) as bus,
        open_node(bus, args.name) as node,
    ):
        print(f"rgs router for robot {bus.robot!r} listening on {', '.join(listen)}", flush=True)
        node.wait_until_stopped()
    return 0


@contextmanager
def _own_user_accepted(bus: BusConfig) -> Iterator[BusConfig]:
    """A router that authenticates as ``bus.user`` also accepts the sessions that present that
    user and password, and only those (a router with a user of its own asks every session for
    credentials: the PC's router, which the PC's services join with the file they share)."""
    from common.bus import read_password

    if not bus.user or bus.credentials_file:
        yield bus
        return
    with tempfile.TemporaryDirectory(prefix="rgs-router-") as folder:  # 0700, removed on exit
        path = Path(folder) / "credentials.txt"
        path.write_text(f"{bus.user}:{read_password(bus)}\n")
        yield bus.model_copy(update={"credentials_file": str(path)})


def _load_service(name: str) -> Any:
    return importlib.import_module(SERVICES[name])


def cmd_run(args: argparse.Namespace) -> int:
    return int(_load_service(args.service).main(args) or 0)


def echo_line(key: str, payload: bytes, binary: bool = False) -> str:
    """One JSON line for a sample: key, kind and data, or an ``error`` field."""
    from common.codec import from_plain, unpack
    from common.errors import DecodeError
    from common.messages import to_plain

    try:
        message = from_plain(unpack(payload), key=key)
    except DecodeError as exc:
        return json.dumps({"key": key, "kind": None, "error": str(exc)})
    data = to_plain(message)
    return json.dumps({"key": key, "kind": data["kind"], "data": data}, default=lambda v: json_default(v, binary))


def cmd_echo(args: argparse.Namespace) -> int:
    import zenoh

    from common.bus import open_session, stop_on_signals
    from common.errors import KeyError_
    from common.keys import Keys

    bus = bus_config(args)
    expr = args.keyexpr if args.keyexpr.startswith("rgs/") else f"{Keys(bus.robot).prefix}/{args.keyexpr}"
    try:
        zenoh.KeyExpr(expr)
    except zenoh.ZError as exc:
        raise KeyError_(f"invalid key expression {expr!r}: {exc}") from None
    done = threading.Event()
    lock = threading.Lock()
    count = 0

    def on_sample(sample: Any) -> None:
        nonlocal count
        line = echo_line(str(sample.key_expr), sample.payload.to_bytes(), args.binary)
        with lock:
            if done.is_set():
                return
            print(line, flush=True)
            count += 1
            if args.count and count >= args.count:
                done.set()

    session = open_session(bus)
    try:
        sub = session.declare_subscriber(expr, on_sample)
        print(json.dumps({"subscribed": expr}), file=sys.stderr, flush=True)
        with stop_on_signals(done.set):
            done.wait(args.timeout)
        sub.undeclare()
    finally:
        session.close()
    return 1 if args.count and count < args.count else 0


def cmd_status(args: argparse.Namespace) -> int:
    from common.bus import open_session, service_health
    from common.keys import Keys

    bus = bus_config(args)
    expected = PROFILES[args.profile] if args.profile else []
    session = open_session(bus)
    try:
        health = service_health(session, Keys(bus.robot), args.timeout, expected=expected)
    finally:
        session.close()
    states = {state: [n for n, h in health.items() if h.state == state] for state in ("alive", "stalled", "gone")}
    if args.json:
        print(json.dumps({"robot": bus.robot, **states, "services": {n: h.to_dict() for n, h in health.items()}}))
    else:
        counts = ", ".join(f"{len(names)} {state}" for state, names in states.items())
        print(f"robot {bus.robot!r}: {counts}" + "".join(f"\n  {status_line(h)}" for h in health.values()))
    return 0


def status_line(health: Any) -> str:
    """One line of ``rgs status``: name, state, process and uptime, per-topic counts, reasons, last error."""
    parts = [f"{health.service:<12} {health.state:<8}"]
    beat = health.beat
    if beat is not None:
        parts.append(f"pid {beat.pid} up {beat.uptime_s:.0f} s")
        for topic, t in beat.topics.items():
            flow = " ".join(f"{what} {n}" for what, n in (("in", t.received), ("out", t.published)) if n)
            drops = ", ".join(
                f"{n} {what}"
                for what, n in (("bad", t.bad), ("stale", t.stale), ("future", t.future), ("failed", t.failed))
                if n
            )
            parts.append(f"{topic}: {flow or 'none'}" + (f" (dropped {drops})" if drops else ""))
        parts += [f"{name} {n}" for name, n in beat.notes.items()]
    line = "  ".join(parts)
    if health.reasons:
        line += "  — " + "; ".join(health.reasons)
    if beat is not None and beat.last_error:
        line += f"\n  {'':<12} last warning: {beat.last_error}"
    return line


def cmd_schema(args: argparse.Namespace) -> int:
    from common.messages import MESSAGE_TYPES, kind_of

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for cls in MESSAGE_TYPES:
        schema = cls.model_json_schema(by_alias=True)
        schema["$id"] = f"rgs.{kind_of(cls)}/{cls.SCHEMA}"
        (out / f"{kind_of(cls)}.schema.json").write_text(json.dumps(schema, indent=2) + "\n")
    print(f"wrote {len(MESSAGE_TYPES)} schemas to {out}")
    return 0


def _local_endpoint(endpoint: str) -> str:
    """The endpoint a process on the same host dials to reach a router listening on ``endpoint``."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    return f"{proto}/127.0.0.1:{port}" if host in ("0.0.0.0", "[::]") else endpoint


def _child_command(name: str, args: argparse.Namespace, listen: list[str]) -> list[str]:
    if name in ROUTERS:
        cmd = ["router", f"--name={name}", *[f"--listen={ep}" for ep in listen]]
        if name == "pc-router":  # it joins the board's router: the file's (or --connect's) endpoints
            cmd += ["--accept-own-user", *[f"--connect={ep}" for ep in bus_config(args).connect]]
        return cmd + (["--zenoh-config", args.zenoh_config] if args.zenoh_config else [])
    # with its own router, a profile's services dial it; otherwise file/env/flags decide
    local = [_local_endpoint(ep) for ep in listen]
    if "pc-router" in PROFILES[args.profile]:
        return ["run", name, *[f"--connect={ep}" for ep in local]]
    connect = args.connect or (local if "router" in PROFILES[args.profile] else [])
    return ["run", name, *[f"--connect={ep}" for ep in connect]]


def cmd_up(args: argparse.Namespace) -> int:
    """Start the services of a profile as separate processes, restart any that dies; stop all on Ctrl-C."""
    from common.bus import stop_on_signals

    listen = args.listen or [DEFAULT_ENDPOINT]
    flags = forward_bus_flags(args, endpoints=False)
    commands: dict[str, list[str]] = {}
    procs: dict[str, subprocess.Popen] = {}
    stop = threading.Event()
    try:
        with stop_on_signals(stop.set):
            for name in PROFILES[args.profile]:
                commands[name] = [sys.executable, "-m", "services", *_child_command(name, args, listen), *flags]
                procs[name] = _start(name, commands[name])
            _supervise(procs, commands, stop, restart=not args.no_restart)
    finally:
        stop_all(procs)
        print("all services stopped", flush=True)
    return 0


def _start(name: str, cmd: list[str]) -> subprocess.Popen:
    proc = start_child(cmd, "listening on" if name in ROUTERS else None)
    print(f"started {name} (pid {proc.pid})", flush=True)
    return proc


class Backoff:
    """Restart delay per service: 0.5 s doubling to 10 s, back to 0.5 s after 30 s up."""

    FIRST_S, MAX_S, STEADY_S = 0.5, 10.0, 30.0

    def __init__(self) -> None:
        self.delay_s = self.FIRST_S
        self.started = time.monotonic()

    def next_delay(self) -> float:
        if time.monotonic() - self.started > self.STEADY_S:
            self.delay_s = self.FIRST_S
        delay, self.delay_s = self.delay_s, min(self.delay_s * 2, self.MAX_S)
        return delay


def _supervise(
    procs: dict[str, subprocess.Popen], commands: dict[str, list[str]], stop: threading.Event, restart: bool
) -> None:
    """Report each child that exits; restart it after its backoff (or, without restart, wait for all)."""
    backoff = {name: Backoff() for name in procs}
    due: dict[str, float] = {}  # name -> monotonic time of its restart
    while not stop.wait(0.1):
        now = time.monotonic()
        for name, proc in procs.items():
            if name not in due and proc.poll() is not None:
                print(f"{name} exited with {proc.returncode}", file=sys.stderr, flush=True)
                due[name] = now + backoff[name].next_delay() if restart else float("inf")
        for name in [n for n, at in due.items() if at <= now]:
            try:
                procs[name] = _start(name, commands[name])
                backoff[name].started = time.monotonic()
                del due[name]
            except RgsError as exc:  # e.g. the router's port still taken: try again later
                print(f"{name} did not restart: {exc}", file=sys.stderr, flush=True)
                due[name] = now + backoff[name].next_delay()
        if not restart and len(due) == len(procs):
            return


# --------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rgs", description="Robot Gaze-Shift: human-like gaze shifts over Zenoh")
    root = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups = {}
    for name, help in GROUPS.items():
        gp = root.add_parser(name, help=help, description=help)
        groups[name] = gp.add_subparsers(dest="target", required=True, metavar="WHAT")
    cli = Cli(root, groups)

    p = cli.add("router", "run a Zenoh router process", cmd_router)
    p.add_argument("--zenoh-config", metavar="JSON5", help="Zenoh config file (access control, TLS), applied first")
    p.add_argument("--name", default="router", help="its name in rgs status (default router; the PC's: pc-router)")
    p.add_argument(
        "--accept-own-user",
        action="store_true",
        help="accept the sessions that present this router's own bus.user and password (the PC's router)",
    )
    p = cli.add("run", "run one service", cmd_run)
    services = p.add_subparsers(dest="service", required=True, metavar="SERVICE")
    for name in SERVICES:
        sp = services.add_parser(name, help=f"the {name} service", parents=[cli.bus_flags])
        _load_service(name).add_arguments(sp)
    p = cli.add("up", "start the services of a profile as processes (Ctrl-C stops all)", cmd_up)
    p.add_argument("--profile", choices=sorted(PROFILES), default="local")
    p.add_argument("--zenoh-config", metavar="JSON5", help="Zenoh config file for the profile's router")
    p.add_argument("--no-restart", action="store_true", help="leave a service that exits stopped (default: restart it)")
    p = cli.add("status", "list the services: alive, stalled or gone, with their message counts", cmd_status)
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for liveliness and heartbeat replies")
    p.add_argument("--profile", choices=sorted(PROFILES), help="also list the profile's services that are not running")
    p.add_argument("--json", action="store_true")
    p = cli.add("echo", "print one JSON line per sample on a key expression", cmd_echo)
    p.add_argument("keyexpr", help="key expression, e.g. rgs/head/gaze/** (relative keys get rgs/<robot>/)")
    p.add_argument("--count", type=int, default=0, help="exit after N samples")
    p.add_argument("--timeout", type=float, default=None, help="exit after S seconds")
    p.add_argument("--binary", action="store_true", help="print binary fields as base64 (default: their size)")
    p = cli.add("schema", "write one JSON Schema per message kind", cmd_schema)
    p.add_argument("--out", required=True, help="output folder")

    for module in PLUGINS:
        importlib.import_module(module).register(cli)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    configure_process()
    return guarded(args.func, args)


if __name__ == "__main__":
    raise SystemExit(main())
