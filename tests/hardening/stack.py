"""The whole local stack under faults: ``rgs up --profile local`` (its own router, capture from
the bundled scenario in real time, the simulated actuator, the memory journal in a work folder,
cheap perception models) watched from a separate session that records every message the loop
puts, with the faults of the fault suite and the invariants checked after each.

``tests/hardening/test_hardening_faults.py`` runs the faults as tests; run as a module it is the
benchmark of the same sequence, writing the measured recovery times to a JSON file::

    python -m tests.hardening.stack --out out/bench/faults.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from common.bus import free_local_endpoint, open_session, wait_for_service
from common.codec import decode, encode, encoding_of
from common.config import BusConfig
from common.errors import DecodeError
from common.keys import Keys
from common.messages import (
    AudioChunk,
    Candidate,
    ColorFrame,
    DepthFrame,
    EmergencyStop,
    EyePose,
    GazeShift,
    GazeTarget,
    HeadPose,
    InteractionHistory,
    JointState,
    Message,
    SceneEvent,
    SceneObservation,
)
from common.robot import load_robot
from services.cli import PROFILES

ROOT = Path(__file__).resolve().parents[2]
RGS = [sys.executable, "-m", "services"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
S = 1_000_000_000
DAY_NS = 86_400 * S
SERVICES = [name for name in PROFILES["local"] if name != "router"]
# one encoder tick of the servos: a goal at a limit may read back this far past it
TICK_RAD = 2 * math.pi / 4096
STALL_S = 6.0
FLOOD = 2000
WATCHED = ("scene", "target", "shift", "joint_state", "estop")
# cheap perception models (the faults are about timing and input, not about what is seen)
CONFIG = """\
capture: {{source: scenario, realtime: true, loop: true}}
actuator: {{backend: sim}}
memory: {{log_path: {journal}}}
perception:
  models: {{faces: haar, landmarks: none, pose: none, hands: none, masks: none}}
  speech: {{enabled: false}}
"""


@dataclass
class Seen:
    """One message the watcher received: when (monotonic, on this machine), on which topic."""

    t: float
    topic: str
    message: Any


class Watcher:
    """A session of its own on the stack's router recording every message on WATCHED, undecoded
    by the bus (no stamp check drops anything here). Messages this process forged are marked by
    their stamps and left out of ``seen``."""

    def __init__(self, endpoint: str):
        self.keys = Keys()
        self.session = open_session(BusConfig(connect=[endpoint]))
        self.cond = threading.Condition()
        self.seen: list[Seen] = []
        self.forged: set[int] = set()  # stamps of what this process put
        self.undecodable: list[str] = []
        self._subs = [self.session.declare_subscriber(self.keys.topic(t), self._on(t)) for t in WATCHED]

    def _on(self, topic: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            t = time.monotonic()
            try:
                message = decode(sample.payload.to_bytes(), None, str(sample.key_expr))
            except DecodeError as exc:
                with self.cond:
                    self.undecodable.append(str(exc))
                return
            with self.cond:
                if getattr(message, "stamp_ns", None) in self.forged:
                    return
                self.seen.append(Seen(t, topic, message))
                self.cond.notify_all()

        return on_sample

    def put(self, topic: str, message: Message, block: bool = True) -> None:
        """Put a forged message on ``topic`` as any client of the router would."""
        with self.cond:
            self.forged.add(message.stamp_ns)
        self.session.put(
            self.keys.topic(topic),
            encode(message),
            encoding=zenoh.Encoding(encoding_of(message)),
            congestion_control=zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP,
        )

    def since(self, t: float, topic: str) -> list[Seen]:
        with self.cond:
            return [s for s in self.seen if s.t >= t and s.topic == topic]

    def wait(self, t: float, topic: str, pred: Callable[[Any], bool], timeout_s: float) -> Seen | None:
        """The first message on ``topic`` received at or after ``t`` that satisfies ``pred``."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while True:
                for s in self.seen:
                    if s.t >= t and s.topic == topic and pred(s.message):
                        return s
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(min(left, 0.5))

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


class Stack:
    """``rgs up --profile local`` in its own process group, its stdout (the launcher's lines) and
    stderr (every service's log) in files under ``workdir``, and a Watcher on its router."""

    def __init__(self, workdir: Path):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.journal = self.workdir / "memory.log"
        self.out_path = self.workdir / "up.out"
        self.log_path = self.workdir / "up.log"
        self.config = self.workdir / "rgs.yaml"
        self.config.write_text(CONFIG.format(journal=self.journal))
        self.robot = load_robot("head")
        self.endpoint = free_local_endpoint()
        self.proc = subprocess.Popen(
            RGS + ["up", "--profile", "local", "--listen", self.endpoint, "--config", str(self.config)],
            stdout=self.out_path.open("w"),
            stderr=self.log_path.open("w"),
            text=True,
            env=ENV,
            start_new_session=True,
        )
        self.watcher: Watcher | None = None

    # ----------------------------------------------------------------- start, stop, reading back

    def start(self, timeout_s: float = 180.0) -> None:
        """Wait until every service is on the bus and the loop executes a shift."""
        deadline = time.monotonic() + timeout_s
        while "listening on" not in self.out():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"rgs up did not start its router:\n{self.out()}\n{self.log()[-3000:]}")
            time.sleep(0.1)
        self.watcher = Watcher(self.endpoint)
        for name in SERVICES:
            left = max(1.0, deadline - time.monotonic())
            assert wait_for_service(self.watcher.session, Keys(), name, left), f"{name} did not come up\n{self.tail()}"
        assert self.executed_shift(time.monotonic(), max(1.0, deadline - time.monotonic())), self.tail()

    def stop(self) -> int:
        """SIGINT to ``rgs up`` (it stops every service); its exit status."""
        if self.watcher is not None:
            self.watcher.close()
            self.watcher = None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        return self.proc.returncode

    def kill(self) -> None:
        """Whatever is left of the process group (a failed run leaves nothing behind)."""
        if self.watcher is not None:
            self.watcher.close()
            self.watcher = None
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()

    def out(self) -> str:
        return self.out_path.read_text()

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def tail(self, n: int = 4000) -> str:
        return f"--- up.out\n{self.out()[-1500:]}\n--- up.log\n{self.log()[-n:]}"

    def pids(self, name: str) -> list[int]:
        """The pids ``rgs up`` printed for ``name``, in order of start."""
        return [int(p) for p in re.findall(rf"^started {name} \(pid (\d+)\)$", self.out(), re.M)]

    def pid(self, name: str) -> int:
        return self.pids(name)[-1]

    def status(self) -> dict:
        """``rgs status --json --profile local`` as an operator runs it."""
        result = subprocess.run(
            RGS + ["status", "--json", "--profile", "local", "--connect", self.endpoint],
            capture_output=True,
            text=True,
            timeout=60,
            env=ENV,
        )
        assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
        return json.loads(result.stdout)

    def wait_all_alive(self, timeout_s: float = 60.0) -> dict:
        """Run status until every service of the profile is alive; the last report."""
        deadline = time.monotonic() + timeout_s
        while True:
            report = self.status()
            if all(n in report["alive"] for n in PROFILES["local"]):
                return report
            if time.monotonic() > deadline:
                states = {n: (s["state"], s["reasons"]) for n, s in report["services"].items()}
                raise AssertionError(f"not every service alive: {states}\n{self.tail()}")

    # ----------------------------------------------------------------- what the loop did

    def executed_shift(self, t: float, timeout_s: float) -> float | None:
        """Monotonic time of the first joint state in mode 'shift' after a GazeShift from motion
        that follows a scene received at or after ``t``: the loop ran end to end on input that came
        after ``t`` (None: not within ``timeout_s``)."""
        w = self.watcher
        assert w is not None
        deadline = time.monotonic() + timeout_s
        scene = w.wait(t, "scene", lambda m: True, timeout_s)
        if scene is None:
            return None
        shift = w.wait(scene.t, "shift", lambda m: m.cycle >= scene.message.cycle, deadline - time.monotonic())
        if shift is None:
            return None
        state = w.wait(shift.t, "joint_state", lambda m: m.mode == "shift", max(0.1, deadline - time.monotonic()))
        return None if state is None else state.t

    def joint_violations(self) -> list[str]:
        """Every joint state of the actuator outside the robot file's limits (one tick of slack)."""
        assert self.watcher is not None
        out = []
        for s in self.watcher.since(0.0, "joint_state"):
            m: JointState = s.message
            angles = {
                "eye_yaw": m.eye.yaw,
                "eye_pitch": m.eye.pitch,
                "head_yaw": m.head.yaw,
                "head_pitch": m.head.pitch,
                "head_roll": m.head.roll,
            }
            for joint, angle in angles.items():
                lo, hi = self.robot.limits_rad(joint)
                if not lo - TICK_RAD <= angle <= hi + TICK_RAD:
                    out.append(
                        f"{joint} {math.degrees(angle):.2f} deg outside [{math.degrees(lo):g}, {math.degrees(hi):g}]"
                    )
        return out

    def tracebacks(self) -> list[str]:
        text = self.out() + self.log()
        return [text[max(0, m.start() - 300) : m.start() + 1500] for m in re.finditer("Traceback", text)]

    def check(self, after: float, what: str, timeout_s: float = 60.0) -> dict[str, Any]:
        """The invariants after a fault that ended at ``after`` (monotonic): every service alive in
        ``rgs status``, no traceback in any log, no joint state beyond its limits, and a new
        GazeShift executed. Returns what was measured: seconds to the executed shift."""
        executed = self.executed_shift(after, timeout_s)
        assert executed is not None, (
            f"{what}: no GazeShift executed within {timeout_s} s after the fault\n{self.tail()}"
        )
        self.wait_all_alive()
        assert not self.tracebacks(), f"{what}: traceback in the stack's log:\n" + "\n----\n".join(self.tracebacks())
        assert not self.joint_violations(), f"{what}: joint state beyond the limits: {self.joint_violations()[:10]}"
        assert self.proc.poll() is None, f"{what}: rgs up exited with {self.proc.returncode}"
        return {"executed_shift_s": round(executed - after, 3)}


# --------------------------------------------------------------------------- the faults


ROUTER_SETTLE_S = 0.3  # after a scene, before the router's kill: every subscriber has had it


def _latest(stack: Stack, topic: str, timeout_s: float = 30.0) -> Any:
    w = stack.watcher
    assert w is not None
    got = w.wait(time.monotonic(), topic, lambda m: True, timeout_s)
    assert got is not None, f"no {topic} within {timeout_s} s\n{stack.tail()}"
    return got.message


def fault_stall(stack: Stack, service: str) -> dict[str, Any]:
    """SIGSTOP ``service`` for STALL_S, SIGCONT; seconds from SIGCONT until its output flows again.

    perception: first scene after SIGCONT, first scene whose window opened after it (live frames).
    memory: first answer to a history GET, first answer that holds the newest scene put before
    the GET (the backlog taken in). Both: the first executed shift."""
    w = stack.watcher
    assert w is not None
    _latest(stack, "scene")
    pid = stack.pid(service)
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(STALL_S)  # the fault itself: the process frozen this long
    finally:
        os.kill(pid, signal.SIGCONT)
    cont = time.monotonic()
    cont_ns = time.time_ns()
    out: dict[str, Any] = {"stall_s": STALL_S}
    if service == "perception":
        first = w.wait(cont, "scene", lambda m: True, 30)
        live = w.wait(cont, "scene", lambda m: m.window_start_ns >= cont_ns, 30)
        assert first is not None and live is not None, f"no scene after the stall\n{stack.tail()}"
        out |= {"first_scene_s": round(first.t - cont, 3), "live_scene_s": round(live.t - cont, 3)}
    elif service == "memory":
        first = caught = None
        deadline = cont + 30
        while (first is None or caught is None) and time.monotonic() < deadline:
            newest = max(x.message.cycle for x in w.since(0.0, "scene"))  # what perception has put so far
            history = _history(w, timeout_s=0.5)
            now = time.monotonic()
            if history is not None:
                first = first or now
                if history.last_cycle is not None and history.last_cycle >= newest:
                    caught = now
            else:
                time.sleep(0.05)
        assert first is not None, f"memory never answered a history GET after the stall\n{stack.tail()}"
        assert caught is not None, f"memory's history never caught up with the scenes\n{stack.tail()}"
        out |= {"first_history_s": round(first - cont, 3), "caught_up_s": round(caught - cont, 3)}
    return out | stack.check(cont, f"stall of {service}")


def _history(w: Watcher, timeout_s: float, parameters: str = "") -> InteractionHistory | None:
    """GET memory/history as the reasoner does; the reply, or None when none came in time."""
    selector = w.keys.history + (f"?{parameters}" if parameters else "")
    for reply in w.session.get(selector, timeout=timeout_s):
        if reply.ok is not None:
            return decode(reply.ok.payload.to_bytes(), InteractionHistory, selector)
    return None


def _colour_frame(stamp_ns: int, index: int) -> ColorFrame:
    import cv2
    import numpy as np

    image = np.full((480, 640, 3), 90, np.uint8)
    return ColorFrame(
        index=index,
        stamp_ns=stamp_ns,
        width=640,
        height=480,
        encoding="jpeg",
        data=cv2.imencode(".jpg", image)[1].tobytes(),
    )


def _shift(stamp_ns: int, cycle: int, eye_yaw: float = 0.1, duration_s: float | None = 0.3) -> GazeShift:
    eye = EyePose(yaw=eye_yaw, pitch=0.05)
    head = HeadPose(yaw=0.2, pitch=0.1, roll=0.0)
    return GazeShift(
        stamp_ns=stamp_ns,
        cycle=cycle,
        target_point=(1.0, 0.2, 0.0),
        eye_start=EyePose(),
        head_start=HeadPose(),
        d_eye=eye,
        d_head=head,
        eye_final=eye,
        head_final=head,
        duration_s=duration_s,
    )


def fault_clock_skew(stack: Stack) -> dict[str, Any]:
    """A colour frame, a scene, a target and a shift stamped a day ahead and a day behind, each
    numbered as the next cycle: refused, the loop goes on with the real ones."""
    w = stack.watcher
    assert w is not None
    scene = _latest(stack, "scene")
    before = {n: s for n, s in stack.status()["services"].items()}
    for skew in (DAY_NS, -DAY_NS):
        stamp = time.time_ns() + skew
        w.put("color", _colour_frame(stamp, 10**6))
        w.put(
            "scene",
            SceneObservation(stamp_ns=stamp + 1, cycle=scene.cycle + 1, window_start_ns=stamp, window_end_ns=stamp),
        )
        w.put("target", GazeTarget(stamp_ns=stamp + 2, cycle=scene.cycle + 1, mark=1, point_3d=(1.0, 0.5, 0.0)))
        w.put("shift", _shift(stamp + 3, scene.cycle + 1, eye_yaw=0.3))
    end = time.monotonic()
    out = stack.check(end, "clock skew")
    # every skewed message was refused by whoever subscribes to it (counted in its heartbeat or logged)
    after = stack.status()["services"]
    refused = {n: _refusals(after[n]) - _refusals(before.get(n, {})) for n in SERVICES if n in after}
    for name in ("perception", "memory", "reasoner", "motion", "actuator"):
        assert refused[name] > 0 or _logged_refusal(stack, name), (
            f"{name} shows no refusal of a skewed message: {refused}"
        )
    return out | {"refused": refused}


def _refusals(entry: dict) -> int:
    topics = entry.get("topics", {})
    return sum(t.get("future", 0) + t.get("stale", 0) + t.get("bad", 0) for t in topics.values())


def _logged_refusal(stack: Stack, service: str) -> bool:
    pattern = re.compile(rf"services\.{service}\.[\w.]*: .*(stamped|refused|ahead|behind|stale|old)", re.I)
    return bool(pattern.search(stack.log()))


def forged_messages(cycle: int) -> list[tuple[str, Message]]:
    """Schema-valid messages with extreme values, one list per key the stack subscribes to."""
    now = time.time_ns()
    long_label = "x" * 256
    long_text = "forged " * 2340  # within LongText
    far = (999.0, -999.0, 999.0)
    person = Candidate(
        mark=1,
        category="person",
        track_id="t" * 128,
        label=long_label,
        box=(-1e5, -1e5, 1e5, 1e5),
        point_2d=(1e5, -1e5),
        point_3d=far,
        confidence=1.0,
    )
    event = SceneEvent(type="speaking", actor="t" * 128, text="y" * 4096, onset_s=3600.0)
    out: list[tuple[str, Message]] = [
        ("color", ColorFrame(index=2**62, width=1, height=1, encoding="rgb8", data=b"\x00\x00\x00", stamp_ns=now)),
        ("color", _colour_frame(now + 1, 0)),
        (
            "depth",
            DepthFrame(index=2**62, width=1, height=1, depth_scale=1e9, data=b"\xff\xff", stamp_ns=now + 2),
        ),
        ("audio", AudioChunk(index=2**62, sample_rate=192_000, data=b"\x00\x80" * 4096, stamp_ns=now + 3)),
        ("audio", AudioChunk(index=0, sample_rate=1, data=b"", stamp_ns=now + 4)),
        (
            "scene",
            SceneObservation(
                stamp_ns=now + 5,
                cycle=2**62,
                description=long_text,
                transcript=long_text,
                candidates=[person] * 256,
                events=[event] * 64,
                source=long_label,
            ),
        ),
        ("scene", SceneObservation(stamp_ns=now + 6, cycle=cycle + 1, candidates=[person], events=[event])),
        (
            "target",
            GazeTarget(stamp_ns=now + 7, cycle=2**62, mark=1, point_3d=far, label=long_label, reason="z" * 4096),
        ),
        ("target", GazeTarget(stamp_ns=now + 8, cycle=cycle + 1, mark=2**40, point_3d=(0.0, 0.0, 0.0))),
        ("target", GazeTarget(stamp_ns=now + 9, cycle=cycle + 1, mark=1, point_3d=(1e3, 1e3, -1e3))),
        ("shift", _shift(now + 10, 2**62)),
        ("shift", _shift(now + 11, cycle + 1, eye_yaw=1e6, duration_s=1e-9)),
        ("shift", _shift(now + 12, cycle + 1, eye_yaw=-1e6, duration_s=10.0)),
        ("shift", _shift(now + 13, cycle + 1).model_copy(update={"target_point": far})),
        (
            "joint_state",
            JointState(
                stamp_ns=now + 14,
                eye=EyePose(yaw=1e6, pitch=-1e6),
                head=HeadPose(yaw=1e6, pitch=1e6, roll=-1e6),
                faults=[long_label] * 256,
                backend="forged",
            ),
        ),
        ("estop", EmergencyStop(stamp_ns=now + 15, engage=False, reason=long_label, origin="o" * 128)),
    ]
    return out


def fault_forged(stack: Stack) -> dict[str, Any]:
    """Every forged message once, and history GETs with extreme parameters; nothing breaks."""
    w = stack.watcher
    assert w is not None
    scene = _latest(stack, "scene")
    messages = forged_messages(scene.cycle)
    for topic, message in messages:
        w.put(topic, message)
    for params in (
        "before=18446744073709551615;images=1",
        "before=0",
        "before=-1",
        "before=x" * 100,
        "images=" + "1" * 4000,
    ):
        _history(w, 5.0, params)
    end = time.monotonic()
    return stack.check(end, "forged messages") | {"forged": len(messages)}


def fault_flood(stack: Stack) -> dict[str, Any]:
    """FLOOD small targets and FLOOD audio chunks in a burst, put as fast as the session takes them."""
    w = stack.watcher
    assert w is not None
    scene = _latest(stack, "scene")
    t0 = time.monotonic()
    now = time.time_ns()
    for i in range(FLOOD):
        w.put(
            "target",
            GazeTarget(stamp_ns=now + 2 * i, cycle=scene.cycle + 1, mark=1, point_3d=(1.0, 0.1, 0.0)),
            block=False,
        )
        w.put("audio", AudioChunk(stamp_ns=now + 2 * i + 1, index=10**6 + i, data=b"\x00\x01" * 160), block=False)
    end = time.monotonic()
    return stack.check(end, "flood") | {"messages": 2 * FLOOD, "burst_s": round(end - t0, 3)}


def fault_kill(stack: Stack, service: str) -> dict[str, Any]:
    """kill -9 of ``service`` (the router too): ``rgs up`` restarts it; seconds from the kill until
    the new process is started, back on the bus, and a shift executed again."""
    w = stack.watcher
    assert w is not None
    _latest(stack, "scene")
    if service == "router":
        # the watcher has the scene, memory may not yet: a router killed mid-delivery loses it for
        # the subscribers it had not reached, which the journal check would count against memory
        time.sleep(ROUTER_SETTLE_S)
    started = len(stack.pids(service))
    old = stack.pid(service)
    t0 = time.monotonic()
    os.kill(old, signal.SIGKILL)
    deadline = t0 + 60
    while len(stack.pids(service)) <= started:
        assert time.monotonic() < deadline, f"rgs up did not restart {service}\n{stack.tail()}"
        time.sleep(0.05)
    restarted = time.monotonic()
    assert wait_for_service(w.session, w.keys, service, 60), f"{service} not back on the bus\n{stack.tail()}"
    back = time.monotonic()
    assert f"{service} exited with -9" in stack.log(), stack.tail()
    return {"restart_s": round(restarted - t0, 3), "on_bus_s": round(back - t0, 3)} | stack.check(
        t0, f"kill -9 of {service}"
    )


def fault_estop(stack: Stack) -> dict[str, Any]:
    """``rgs estop``: the actuator reports estop with torque off within 100 ms of the stop's put;
    ``rgs estop --release`` clears it and the loop moves the head again."""
    w = stack.watcher
    assert w is not None
    stack.executed_shift(time.monotonic(), 30)
    t0 = time.monotonic()
    engaged = subprocess.run(
        RGS + ["estop", "--connect", stack.endpoint, "--reason", "fault suite"],
        capture_output=True,
        text=True,
        timeout=60,
        env=ENV,
    )
    assert engaged.returncode == 0, engaged.stderr
    stop = w.wait(t0, "estop", lambda m: m.engage, 10)
    assert stop is not None, "the e-stop was not seen on the bus"
    state = w.wait(t0, "joint_state", lambda m: m.mode == "estop" and not m.torque_on, 10)
    assert state is not None, f"the actuator never reported estop\n{stack.tail()}"
    # no shift moves the head while stopped
    held = w.wait(state.t, "joint_state", lambda m: m.mode != "estop" or m.torque_on, 3.0)
    assert held is None, f"the actuator left estop by itself: {held.message}"
    t1 = time.monotonic()
    released = subprocess.run(
        RGS + ["estop", "--release", "--connect", stack.endpoint], capture_output=True, text=True, timeout=60, env=ENV
    )
    assert released.returncode == 0, released.stderr
    # the stop's stamp (when rgs estop put it) to the stamp of the actuator's first stopped state,
    # one clock: the actuator's reaction, not the watcher's own delivery delays
    reaction_s = (state.message.stamp_ns - stop.message.stamp_ns) / 1e9
    return {"estop_to_state_s": round(reaction_s, 4)} | stack.check(t1, "e-stop release")


def read_journal(stack: Stack) -> dict[str, Any]:
    """``rgs memory dump --log FILE`` after the stack stopped: the records and the skipped ranges."""
    result = subprocess.run(
        RGS + ["memory", "dump", "--log", str(stack.journal)], capture_output=True, text=True, timeout=120, env=ENV
    )
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
    records = [json.loads(line) for line in result.stdout.splitlines() if line.strip()]
    skipped = json.loads(result.stderr.strip().splitlines()[-1])["skipped"] if '"skipped"' in result.stderr else 0
    return {"records": len(records), "skipped": skipped, "stderr": result.stderr.strip()[-2000:], "plain": records}


SEQUENCE: list[tuple[str, Callable[[Stack], dict[str, Any]]]] = [
    ("stall_perception", lambda s: fault_stall(s, "perception")),
    ("stall_memory", lambda s: fault_stall(s, "memory")),
    ("clock_skew", fault_clock_skew),
    ("forged", fault_forged),
    ("flood", fault_flood),
    *[(f"kill_{name}", lambda s, name=name: fault_kill(s, name)) for name in SERVICES],
    ("kill_router", lambda s: fault_kill(s, "router")),
    ("estop", fault_estop),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.hardening.stack", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/bench/faults.json", help="JSON file of the measured recovery times")
    parser.add_argument("--keep", help="folder for the stack's logs and journal (default: a temporary one)")
    parser.add_argument("--faults", help="comma-separated names of the faults to run (default: all, in order)")
    args = parser.parse_args(argv)
    names = [n for n, _ in SEQUENCE]
    chosen = args.faults.split(",") if args.faults else names
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        parser.error(f"unknown faults {unknown}; known: {names}")
    with tempfile.TemporaryDirectory() as tmp:
        stack = Stack(Path(args.keep or tmp))
        results: dict[str, Any] = {}
        try:
            t0 = time.monotonic()
            stack.start()
            results["start_s"] = round(time.monotonic() - t0, 3)
            for name, fault in [(n, f) for n, f in SEQUENCE if n in chosen]:
                results[name] = fault(stack)
                print(name, json.dumps(results[name]), flush=True)
            assert stack.stop() == 0, stack.tail()
            journal = read_journal(stack)
            results["journal"] = {k: journal[k] for k in ("records", "skipped")}
            results["tracebacks"] = len(stack.tracebacks())
        finally:
            stack.kill()
    record = {"command": "python -m tests.hardening.stack", "date": time.strftime("%Y-%m-%d"), "results": results}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
