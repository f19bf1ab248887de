"""``rgs bench actuator``: control-loop tick jitter at 100 Hz and 5-servo sync round trips.

Everything runs against the servo simulator on a pty, served from a separate process (as a
real bus adapter would be), so the numbers include the real protocol code, pyserial and the
kernel's pty. Baselines measured in the same run: a bare loop with the same scheduler and no
work (jitter), and a one-servo READ round trip (bus latency).
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing as mp
import platform
import time
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)
IDS = (1, 2, 3, 4, 5)


def _serve(protocol: str, conn, stop, priority: int) -> None:
    from services.actuator.controller import set_realtime
    from services.actuator.servo_sim import ServoSimulator

    set_realtime(priority)  # the simulator thread inherits it
    with ServoSimulator(protocol, IDS) as sim:
        conn.send(sim.path)
        stop.wait()


class SimulatorProcess:
    """A ServoSimulator in a child process; ``path`` is its pty."""

    def __init__(self, protocol: str, priority: int = 0):
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=_serve, args=(protocol, child, self._stop, priority), daemon=True)
        self._proc.start()
        if not parent.poll(30.0):
            self._proc.kill()
            raise RuntimeError("servo simulator process did not start")
        self.path: str = parent.recv()

    def __enter__(self) -> SimulatorProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._proc.join(timeout=5.0)


def stats_ms(samples_s: list[float]) -> dict[str, float]:
    a = np.asarray(samples_s) * 1000.0
    return {
        "n": int(a.size),
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
        "mean_ms": float(a.mean()),
    }


def bare_loop_jitter(rate_hz: float, seconds: float) -> list[float]:
    """Lateness of each tick of the controller's scheduler with no work (baseline)."""
    import threading

    stop = threading.Event()
    period = 1.0 / rate_hz
    late: list[float] = []
    due = time.monotonic()
    end = due + seconds
    while due < end:
        late.append(time.monotonic() - due)
        due += period
        delay = due - time.monotonic()
        if delay > 0:
            stop.wait(delay)
    return late


def controller_jitter(protocol: str, port: str, seconds: float, priority: int = 0) -> tuple[list[float], dict]:
    """Run the real controller on the simulator pty with a gaze shift every 1.5 s."""
    from common.messages import EyePose, GazeShift, HeadPose
    from services.actuator import servo_controller
    from services.actuator.controller import ControlSettings

    controller = servo_controller(protocol, port, settings=ControlSettings(realtime_priority=priority))
    controller.start()
    shifts = 0
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            sign = 1 if shifts % 2 else -1
            yaw = math.radians(25) * sign
            controller.submit(
                GazeShift(
                    target_point=(1.0, math.tan(yaw) * 1.0, 0.0),
                    eye_start=EyePose(),
                    head_start=HeadPose(),
                    d_eye=EyePose(),
                    d_head=HeadPose(),
                    eye_final=EyePose(yaw=0.3 * yaw),
                    head_final=HeadPose(yaw=0.7 * yaw),
                )
            )
            shifts += 1
            time.sleep(min(1.5, max(0.0, end - time.monotonic())))
    finally:
        controller.stop(rest=True)
    late = list(controller.tick_starts)
    work = stats_ms(list(controller.tick_durations))
    return late, {"ticks": len(late), "shifts": shifts, "tick_work": work, "faults_at_end": controller.state.faults}


def round_trips(protocol: str, port: str, n: int) -> dict[str, dict[str, float]]:
    """Sync write (goals) + sync read (present) for 5 servos, and a one-servo READ, n times each."""
    from services.actuator.families import open_bus

    with open_bus(protocol, port, timeout_s=0.05) as bus:
        goals = {i: 2048 for i in IDS}
        sync, single = [], []
        for _ in range(50):  # warm-up
            bus.sync_write_register("Goal_Position", goals)
            bus.sync_read_register("Present_Position", IDS)
        for _ in range(n):
            t = time.perf_counter()
            bus.sync_write_register("Goal_Position", goals)
            values, failed = bus.sync_read_register("Present_Position", IDS)
            sync.append(time.perf_counter() - t)
            if failed or len(values) != len(IDS):
                raise RuntimeError(f"sync read failed: {failed}")
        for _ in range(n):
            t = time.perf_counter()
            bus.read_register(1, "Present_Position")
            single.append(time.perf_counter() - t)
    return {"sync_write_read_5": stats_ms(sync), "read_1": stats_ms(single)}


def in_thread(fn, priority: int):
    """Run ``fn()`` in a thread at SCHED_FIFO ``priority`` (0: normal) and return its result."""
    import threading

    from services.actuator.controller import set_realtime

    box: dict = {}

    def target() -> None:
        set_realtime(priority)
        try:
            box["value"] = fn()
        except BaseException as exc:  # re-raised in the caller
            box["error"] = exc

    t = threading.Thread(target=target)
    t.start()
    t.join()
    if "error" in box:
        raise box["error"]
    return box["value"]


def realtime_allowed(priority: int = 50) -> bool:
    import os

    return in_thread(lambda: os.sched_getscheduler(0) == os.SCHED_FIFO, priority)


def run_variant(priority: int, seconds: float, n_round_trips: int) -> dict:
    """Baseline and both protocols with every thread (and the simulator) at ``priority``."""
    out: dict = {"bare_loop_jitter": stats_ms(in_thread(lambda: bare_loop_jitter(100.0, seconds), priority))}
    for protocol in ("feetech", "dynamixel"):
        with SimulatorProcess(protocol, priority) as sim:
            rt = in_thread(lambda p=protocol, path=sim.path: round_trips(p, path, n_round_trips), priority)
            late, info = controller_jitter(protocol, sim.path, seconds, priority)
        entry = {"round_trip": rt, "controller_jitter": stats_ms(late), **info}
        entry["ratio_sync_to_read_1_p50"] = rt["sync_write_read_5"]["p50_ms"] / rt["read_1"]["p50_ms"]
        entry["ratio_jitter_to_bare_p99"] = entry["controller_jitter"]["p99_ms"] / max(
            1e-6, out["bare_loop_jitter"]["p99_ms"]
        )
        out[protocol] = entry
    return out


def run_bench(out: str, seconds: float = 5.0, n_round_trips: int = 2000) -> dict:
    """Run the normal-priority variant and, where permitted, the SCHED_FIFO one; write JSON."""
    results: dict = {
        "host": {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "cpus": mp.cpu_count(),
            "load_avg_1m_at_start": _load(),
        },
        "date": time.strftime("%Y-%m-%d"),
        "rate_hz": 100.0,
        "targets": {"tick_jitter_p99_ms": 2.0, "sync_round_trip_ms": 2.0},
        "variants": {},
    }
    variants = {"normal": 0}
    if realtime_allowed(50):
        variants["sched_fifo_50"] = 50
    for name, priority in variants.items():
        results["variants"][name] = run_variant(priority, seconds, n_round_trips)
        _print(name, results["variants"][name])
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")
    return results


def _load() -> float | None:
    try:
        import os

        return os.getloadavg()[0]
    except OSError:
        return None


def _print(name: str, r: dict) -> None:
    b = r["bare_loop_jitter"]
    print(f"[{name}] tick jitter at 100 Hz, bare loop (baseline): p50 {b['p50_ms']:.3f} ms  p99 {b['p99_ms']:.3f} ms")
    for protocol in ("feetech", "dynamixel"):
        e = r[protocol]
        j, s, p = e["controller_jitter"], e["round_trip"]["sync_write_read_5"], e["round_trip"]["read_1"]
        w = e["tick_work"]
        print(
            f"[{name}] {protocol}: controller jitter p50 {j['p50_ms']:.3f} ms  p99 {j['p99_ms']:.3f} ms "
            f"(x{e['ratio_jitter_to_bare_p99']:.2f} of bare p99, {e['ticks']} ticks, {e['shifts']} shifts); "
            f"tick work p50 {w['p50_ms']:.3f} ms  p99 {w['p99_ms']:.3f} ms"
        )
        print(
            f"[{name}] {protocol}: sync write+read 5 servos p50 {s['p50_ms']:.3f} ms  p99 {s['p99_ms']:.3f} ms; "
            f"1-servo read p50 {p['p50_ms']:.3f} ms  p99 {p['p99_ms']:.3f} ms (x{e['ratio_sync_to_read_1_p50']:.2f})"
        )
