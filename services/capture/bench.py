"""``rgs bench capture``: renderer, encoders and frame transport, each beside a baseline."""

from __future__ import annotations

import argparse
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from common.benchmark import timed


def _print(name: str, row: dict[str, Any]) -> None:
    print(f"{name:34s} " + "  ".join(f"{k}={v}" for k, v in row.items()), flush=True)


def bench_render(n: int) -> dict[str, Any]:
    from common.scenario import load_scenario
    from simulation import DEMO_SCENARIO
    from simulation.render import ScenarioRenderer
    from simulation.render.scene import Canvas

    r = ScenarioRenderer(load_scenario(DEMO_SCENARIO))
    r.frame(0)
    i = iter(range(10**9))
    full = timed(lambda: r.frame(int(8.0 * 15) + next(i) % 30), n)
    base = timed(lambda: Canvas.copy_of(r.static_background()), n)
    return {
        "frame_640x480": full,
        "baseline_background_copy": base,
        "ratio": round(full["median_ms"] / max(base["median_ms"], 1e-6), 1),
    }


def bench_encode(n: int) -> dict[str, Any]:
    from common.scenario import load_scenario
    from services.capture.base import RgbdFrame
    from services.capture.core import color_message, depth_message
    from simulation import DEMO_SCENARIO
    from simulation.render import ScenarioRenderer

    f = ScenarioRenderer(load_scenario(DEMO_SCENARIO)).frame(100)
    frame = RgbdFrame(0, 0.0, f.color, f.depth)
    out = {enc: timed(lambda enc=enc: color_message(frame, 0, enc, 90), n) for enc in ("jpeg", "png", "rgb8")}
    out["depth_u16"] = timed(lambda: depth_message(frame, 0, 0.001), n)
    out["depth_png16"] = timed(lambda: depth_message(frame, 0, 0.001, "png16"), n)
    out["jpeg_bytes"] = len(color_message(frame, 0, "jpeg", 90).data)
    out["depth_raw16_bytes"] = len(depth_message(frame, 0, 0.001).data)
    out["depth_png16_bytes"] = len(depth_message(frame, 0, 0.001, "png16").data)
    out["depth_png16_half"] = timed(lambda: depth_message(frame, 0, 0.001, "png16", 2), n)
    out["depth_png16_half_bytes"] = len(depth_message(frame, 0, 0.001, "png16", 2).data)
    out["ratio_jpeg_vs_rgb8"] = round(out["jpeg"]["median_ms"] / max(out["rgb8"]["median_ms"], 1e-6), 1)
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _counter(got: list[int], done: threading.Event, n: int) -> Callable[[Any, str], None]:
    """A subscriber callback that counts into ``got[0]`` and sets ``done`` at ``n``."""

    def on(message: Any, key: str) -> None:
        got[0] += 1
        if got[0] >= n:
            done.set()

    return on


def bench_transport(n: int) -> dict[str, Any]:
    from common.bus import open_node, open_session
    from common.config import BusConfig
    from common.messages import ColorFrame
    from services.capture.core import ShmPublisher

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = open_session(BusConfig(mode="router", listen=[endpoint], connect=[], shared_memory=True))
    msg = ColorFrame(index=0, width=640, height=480, encoding="rgb8", data=bytes(640 * 480 * 3))
    out: dict[str, Any] = {}
    try:
        for shm in (False, True):
            bus = BusConfig(mode="peer", connect=[endpoint], shared_memory=shm)
            with open_node(bus, "bench-pub") as pub_node, open_node(bus, "bench-sub") as sub_node:
                got, done = [0], threading.Event()
                sub_node.subscribe("color", ColorFrame, _counter(got, done, n))
                pub = (
                    ShmPublisher(pub_node.session, pub_node.key("color"), ColorFrame, 64 << 20)
                    if shm
                    else pub_node.publisher("color", ColorFrame)
                )
                pub.wait_for_subscribers(5.0)
                t = time.perf_counter()
                sent = 0
                while not done.is_set() and time.perf_counter() - t < 20:
                    pub.put(msg)
                    sent += 1
                    time.sleep(0.002)
                done.wait(5.0)
                dt = time.perf_counter() - t
                out["shm" if shm else "tcp"] = {"received": got[0], "sent": sent, "fps": round(got[0] / dt, 1)}
                if shm:
                    pub.undeclare()
    finally:
        router.close()
    return out


def run_bench(args: argparse.Namespace) -> dict[str, Any]:
    n = int(args.frames)
    result: dict[str, Any] = {"date": time.strftime("%Y-%m-%d"), "machine": {"cpus": __import__("os").cpu_count()}}
    for name, fn in (
        ("render", lambda: bench_render(n)),
        ("encode", lambda: bench_encode(n)),
        ("transport_rgb8_640x480", lambda: bench_transport(n)),
    ):
        result[name] = fn()
        _print(name, {k: v for k, v in result[name].items()})
    return result
