"""``rgs bench recorder``: what a recording loses, and what the live view costs.

* **loss**: a router and the recorder (``python -m services.recorder --out``) run as processes;
  this process publishes ``--cycles`` cycles of a robot's traffic at its real rates
  (``services.recorder.traffic``: 15 fps JPEG colour and depth, 40 ms audio, 50 Hz joint states,
  a scene, a target and a shift per cycle), then stops the recorder and reads the file back with
  the ``mcap`` reader: samples published vs recorded, per key.
  ``--load N`` runs N busy processes beside it (a loaded host: every process is starved now and
  then); ``--queue-batches 2,16`` repeats the count with each link queue length
  (``bus.tx_queue_batches``; Zenoh's default is 2) for a baseline in the same run.
* **view**: the recorder as a view only (``--port``), a Foxglove WebSocket client subscribed to
  every view channel (images, depth, 3-D scene, transforms, plots; not the raw RGS channels), ``--view-seconds`` of 15 fps traffic: the view process's CPU time (user +
  system, from /proc) over the wall time, in percent of one core, and what the client received;
  measured twice in the same run: with glibc's allocator defaults (``RGS_KEEP_FREED_MEMORY=0``,
  the baseline) and as RGS runs (``common.process.keep_freed_memory``).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from common.errors import RgsError
from common.process import KEEP_FREED_MEMORY_ENV, cpu_seconds, minor_faults

QUEUE_ENV = "RGS_TX_QUEUE_BATCHES"  # bus.tx_queue_batches of the children (common.config env layer)


def _recorder(endpoint: str, extra: list[str], env: dict[str, str] | None = None) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "services.recorder", f"--connect={endpoint}", "--log-level", "WARNING", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})
    line = proc.stdout.readline() if proc.stdout else ""
    if '"recording"' not in line:
        proc.kill()
        raise RgsError(f"the recorder did not start: {line.strip() or 'no output'}")
    return proc


def _stop(proc: subprocess.Popen) -> dict[str, Any]:
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    lines = [ln for ln in (out or "").splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {}


def bench_loss(
    endpoint: str, folder: Path, cycles: int, frames_per_cycle: int, rate: float, queue_batches: int | None = None
) -> dict[str, Any]:
    from common.bus import open_node
    from common.config import BusConfig
    from services.recorder import mcap_file
    from services.recorder.traffic import Traffic

    path = folder / "loss.mcap"
    proc = _recorder(endpoint, ["--out", str(path)])
    bus = BusConfig(connect=[endpoint], **({"tx_queue_batches": queue_batches} if queue_batches else {}))
    try:
        with open_node(bus, "traffic") as node:
            traffic = Traffic(node, frames_per_cycle=frames_per_cycle)
            if not traffic.wait_for(20.0):
                raise RgsError("the recorder did not subscribe in 20 s")
            published = traffic.publish(cycles, rate)
            time.sleep(1.0)  # the last samples reach the recorder
    finally:
        summary = _stop(proc)
    recorded: dict[str, int] = {}
    for sample in mcap_file.raw_samples(path):
        recorded[sample.key] = recorded.get(sample.key, 0) + 1
    per_key = {
        key: {"published": n, "recorded": recorded.get(key, 0), "lost": n - recorded.get(key, 0)}
        for key, n in sorted(published.per_key.items())
    }
    return {
        "cycles": cycles,
        "tx_queue_batches": bus.tx_queue_batches,
        "frames_per_cycle": frames_per_cycle,
        "rate": rate,
        "seconds": round(published.seconds, 2),
        "published": published.total,
        "recorded": sum(v["recorded"] for v in per_key.values()),
        "lost": sum(v["lost"] for v in per_key.values()),
        "per_key": per_key,
        "file_mb": round(path.stat().st_size / 1e6, 2),
        "recorder_summary": summary,
    }


def bench_view(endpoint: str, seconds: float, frames_per_cycle: int, keep_freed_memory: bool = True) -> dict[str, Any]:
    import socket

    from common.bus import open_node
    from common.config import BusConfig
    from services.recorder.traffic import Traffic
    from services.recorder.wsclient import FoxgloveClient

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = _recorder(endpoint, ["--port", str(port)], {KEEP_FREED_MEMORY_ENV: "1" if keep_freed_memory else "0"})
    client = None
    try:
        with open_node(BusConfig(connect=[endpoint]), "traffic") as node:
            traffic = Traffic(node, frames_per_cycle=frames_per_cycle)
            if not traffic.wait_for(20.0):
                raise RgsError("the view did not subscribe in 20 s")
            traffic.publish(1)  # every channel exists and is advertised
            client = FoxgloveClient("127.0.0.1", port).start()
            deadline = time.monotonic() + 10
            # what a Foxglove user watches: the view channels (the raw RGS ones are for replay)
            while time.monotonic() < deadline and len(client.subscribe_all(skip=("rgs/",))) == 0:
                time.sleep(0.2)
            time.sleep(1.0)
            client.subscribe_all(skip=("rgs/",))
            cycles = max(1, round(seconds * traffic.fps / frames_per_cycle))
            cpu0, faults0, t0 = cpu_seconds(proc.pid) or 0.0, minor_faults(proc.pid) or 0, time.monotonic()
            published = traffic.publish(cycles)
            cpu1, faults1, t1 = cpu_seconds(proc.pid) or 0.0, minor_faults(proc.pid) or 0, time.monotonic()
            time.sleep(0.5)
            received = dict(client.counts)
    finally:
        if client is not None:
            client.close()
        _stop(proc)
    return {
        "keep_freed_memory": keep_freed_memory,
        "fps": traffic.fps,
        "seconds": round(t1 - t0, 2),
        "published": published.total,
        "cpu_percent_of_one_core": round(100 * (cpu1 - cpu0) / (t1 - t0), 2),
        "page_faults_per_s": round((faults1 - faults0) / (t1 - t0)),
        "channels_received": len(received),
        "received_per_topic": dict(sorted(received.items())),
    }


@contextmanager
def _router(queue_batches: int | None = None) -> Iterator[str]:
    """A router's endpoint; with ``queue_batches``, the children started meanwhile (the router,
    the recorder) get that link queue length through the environment (``bus.tx_queue_batches``)."""
    from common.bus import free_local_endpoint
    from common.process import start_child, stop_all

    before = os.environ.get(QUEUE_ENV)
    if queue_batches:
        os.environ[QUEUE_ENV] = str(queue_batches)
    endpoint = free_local_endpoint()
    try:
        cmd = [sys.executable, "-m", "services", "router", f"--listen={endpoint}"]
        router = start_child(cmd, "listening on")
        try:
            yield endpoint
        finally:
            stop_all({"router": router})
    finally:
        if before is None:
            os.environ.pop(QUEUE_ENV, None)
        else:
            os.environ[QUEUE_ENV] = before


def _busy(n: int) -> list[subprocess.Popen]:
    """``n`` processes that spin on a core each (the load of ``--load``)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def run_bench(args: argparse.Namespace) -> dict[str, Any]:
    started = time.time()
    losses = []
    busy = _busy(args.load)
    try:
        for q in args.queue_batches or [None]:
            with _router(q) as endpoint, tempfile.TemporaryDirectory() as tmp:
                losses.append(bench_loss(endpoint, Path(tmp), args.cycles, args.frames_per_cycle, args.rate, q))
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()
    load_after_loss = os.getloadavg()
    views = []
    for keep in (False, True):  # glibc's allocator defaults first: the baseline
        with _router() as endpoint:
            views.append(bench_view(endpoint, args.view_seconds, args.frames_per_cycle, keep))
    default, view = (v["cpu_percent_of_one_core"] for v in views)
    return {
        "bench": "recorder",
        "command": "rgs bench recorder " + " ".join(sys.argv[3:]),
        "date": time.strftime("%Y-%m-%d %H:%M", time.localtime(started)),
        "load_average": os.getloadavg(),
        "load_average_after_loss": load_after_loss,
        "busy_processes": args.load,
        "cpus": os.cpu_count(),
        "loss": losses[-1],
        "loss_by_queue_batches": [
            {"tx_queue_batches": x["tx_queue_batches"], "published": x["published"], "lost": x["lost"]} for x in losses
        ],
        "view": views[1],
        "view_default_allocator": {
            k: views[0][k] for k in ("seconds", "cpu_percent_of_one_core", "page_faults_per_s", "channels_received")
        },
        "view_cpu_ratio_to_default_allocator": round(view / default, 3) if default else None,
    }
