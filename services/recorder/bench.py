"""``rgs bench recorder``: what a recording loses, and what the live view costs.

* **loss**: a router and the recorder (``python -m services.recorder --out``) run as processes;
  this process publishes ``--cycles`` cycles of a robot's traffic at its real rates
  (``services.recorder.traffic``: 15 fps JPEG colour and depth, 40 ms audio, 50 Hz joint states,
  a scene, a target and a shift per cycle), then stops the recorder and reads the file back with
  the ``mcap`` reader: samples published vs recorded, per key.
* **view**: the recorder as a view only (``--port``), a Foxglove WebSocket client subscribed to
  every view channel (images, depth, 3-D scene, transforms, plots; not the raw RGS channels), ``--view-seconds`` of 15 fps traffic: the view process's CPU time (user +
  system, from /proc) over the wall time, in percent of one core, and what the client received.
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
from pathlib import Path
from typing import Any

from common.errors import RgsError


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _recorder(endpoint: str, extra: list[str]) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "services.recorder", f"--connect={endpoint}", "--log-level", "WARNING", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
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


def bench_loss(endpoint: str, folder: Path, cycles: int, frames_per_cycle: int, rate: float) -> dict[str, Any]:
    from common.bus import open_node
    from common.config import BusConfig
    from services.recorder import mcap_file
    from services.recorder.traffic import Traffic

    path = folder / "loss.mcap"
    proc = _recorder(endpoint, ["--out", str(path)])
    try:
        with open_node(BusConfig(connect=[endpoint]), "traffic") as node:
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


def bench_view(endpoint: str, seconds: float, frames_per_cycle: int) -> dict[str, Any]:
    import socket

    from common.bus import open_node
    from common.config import BusConfig
    from services.recorder.traffic import Traffic
    from services.recorder.wsclient import FoxgloveClient

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = _recorder(endpoint, ["--port", str(port)])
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
            cpu0, t0 = cpu_seconds(proc.pid), time.monotonic()
            published = traffic.publish(cycles)
            cpu1, t1 = cpu_seconds(proc.pid), time.monotonic()
            time.sleep(0.5)
            received = dict(client.counts)
    finally:
        if client is not None:
            client.close()
        _stop(proc)
    return {
        "fps": traffic.fps,
        "seconds": round(t1 - t0, 2),
        "published": published.total,
        "cpu_percent_of_one_core": round(100 * (cpu1 - cpu0) / (t1 - t0), 2),
        "channels_received": len(received),
        "received_per_topic": dict(sorted(received.items())),
    }


def run_bench(args: argparse.Namespace) -> dict[str, Any]:
    from common.bus import free_local_endpoint
    from common.process import start_child, stop_all

    endpoint = free_local_endpoint()
    procs = {
        "router": start_child([sys.executable, "-m", "services", "router", f"--listen={endpoint}"], "listening on")
    }
    started = time.time()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            loss = bench_loss(endpoint, Path(tmp), args.cycles, args.frames_per_cycle, args.rate)
        view = bench_view(endpoint, args.view_seconds, args.frames_per_cycle)
    finally:
        stop_all(procs)
    return {
        "bench": "recorder",
        "command": "rgs bench recorder " + " ".join(sys.argv[3:]),
        "date": time.strftime("%Y-%m-%d %H:%M", time.localtime(started)),
        "load_average": os.getloadavg(),
        "cpus": os.cpu_count(),
        "loss": loss,
        "view": view,
    }
