"""The board and the PC as two hosts: the board profile in one network namespace, the PC profile
in another, joined by a veth pair that ``tc tbf`` shapes like a real link.

``deploy/two-hosts.sh`` makes and removes the namespaces (people use it by hand too);
``TwoHosts`` drives that script, and ``two_hosts_bench`` runs the system across it:

* the board (namespace ``ID-board``, 10.47.0.1): ``rgs up --profile board`` (the router with the
  access control of ``deploy/zenoh/board-router.json5`` and test credentials, the capture
  playing the bundled demo scene in real time with the depth settings of
  ``deploy/config/board.yaml`` (rendered ahead, then played in real time and looped: a camera's
  board costs the host nothing), the actuator on Feetech servos simulated on a pty by
  ``rgs servo-sim``) and an observer that reads the loop on the board's router as user viewer;
* the PC (namespace ``ID-pc``, 10.47.0.2): ``rgs up --profile pc`` (the PC's router, joined to
  the board's over the link as user pc, and perception, memory, reasoner, motion on it).

Figures: ``end_to_end_ms`` is a window's end (the scene's ``window_end_ns``, the capture's
clock) to the first joint state in mode ``shift`` the actuator stamped after that cycle's
gaze shift reached the board (both namespaces share one clock; the actuator publishes every
control tick here, so this is the tick that wrote the shift's first servo goal, within one
10 ms tick); a cycle is lost when its window closed and no shift of it was executed, unless
its target had no 3-D point (motion holds then; counted as ``holds``);
``board_to_pc_mbit_s`` is what the board's end of the veth sent while the cycles were
measured (its ``tx_bytes``). Shared memory stays off on both sides (the namespaces share
/dev/shm). After the cycles, optionally: the cable pulled for ``cut_s`` seconds right after a
shift started (what the actuator did meanwhile, and link restored → next shift executed), and
the board's router killed (``rgs up`` starts it again; router back → next shift executed).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml

from common.benchmark import percentiles
from common.errors import ConfigError, RgsError

log = logging.getLogger(__name__)
REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "deploy" / "two-hosts.sh"
BOARD_IP, PC_IP, PORT = "10.47.0.1", "10.47.0.2", 7447
TARGETS = {"end_to_end_p95_ms": 80.0, "lost_cycles": 0, "board_to_pc_mbit_s": 15.0, "back_to_gaze_s": 5.0}
DEFAULT_OUT = "out/bench/two-hosts.json"


# --------------------------------------------------------------------------- the two hosts


def unavailable() -> str | None:
    """Why two namespaces cannot be made here (None when they can)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    for tool in ("ip", "tc"):
        if shutil.which(tool) is None:
            return f"no '{tool}' command (iproute2)"
    probe = f"rgsprobe{secrets.token_hex(3)}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"cannot make a network namespace: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "delete", probe], capture_output=True)
    return None


class TwoHosts:
    """Namespaces ``ID-board`` and ``ID-pc`` through deploy/two-hosts.sh; ``with`` removes them
    at the end whatever happened. The id is unique per instance, so parallel runs do not meet."""

    def __init__(self, ident: str | None = None):
        self.id = ident or f"rgs{secrets.token_hex(4)}"
        self.board_ns, self.pc_ns = f"{self.id}-board", f"{self.id}-pc"
        self.board_if, self.pc_if = f"{self.id}-b", f"{self.id}-p"

    def _script(self, *args: str) -> str:
        done = subprocess.run(["bash", str(SCRIPT), "-n", self.id, *args], capture_output=True, text=True)
        if done.returncode != 0:
            raise RgsError(f"two-hosts {' '.join(args)}: {done.stderr.strip() or done.returncode}")
        return done.stdout.strip()

    def up(self) -> None:
        self._script("up")

    def down(self) -> None:
        self._script("down")

    def shape(self, mbit_s: float) -> None:
        self._script("shape", f"{mbit_s:g}")

    def cut(self) -> None:
        self._script("cut")

    def restore(self) -> None:
        self._script("restore")

    def tx_bytes(self, side: str) -> int:
        return int(self._script("tx-bytes", side))

    def exec_prefix(self, side: str) -> list[str]:
        """Command prefix that runs a program inside ``side`` (board or pc)."""
        return ["bash", str(SCRIPT), "-n", self.id, "exec", side]

    def __enter__(self) -> TwoHosts:
        self.up()
        return self

    def __exit__(self, *exc: object) -> None:
        self.down()


# --------------------------------------------------------------------------- children


class Child:
    """A child process whose output goes to a log file; each line is also kept with its arrival
    time (monotonic) so a caller can wait for one."""

    def __init__(self, name: str, cmd: list[str], log_file: Path, cwd: Path | None = None, keep: bool = True):
        self.name, self.log_file = name, log_file
        self.lines: list[tuple[float, str]] = []
        self.keep = keep
        self._cond = threading.Condition()
        self._handle = log_file.open("w")
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd, start_new_session=True
        )
        self._thread = threading.Thread(target=self._read, name=f"read-{name}", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        stdout = self.proc.stdout
        if stdout is None:
            return
        for line in stdout:
            t = time.monotonic()
            self._handle.write(line)
            self._handle.flush()
            self.on_line(t, line.rstrip("\n"))
        with self._cond:
            self._cond.notify_all()

    def on_line(self, t: float, line: str) -> None:
        if self.keep:
            with self._cond:
                self.lines.append((t, line))
                self._cond.notify_all()

    def wait_line(self, text: str, after: float, timeout_s: float) -> float | None:
        """Arrival time of the first line holding ``text`` that came after ``after`` (None: timeout)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for t, line in self.lines:
                    if t > after and text in line:
                        return t
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    return None
                self._cond.wait(min(left, 0.2))

    def check(self) -> None:
        code = self.proc.poll()
        if code is not None:
            raise RgsError(f"{self.name} exited with code {code} (see {self.log_file})")

    def stop(self, timeout_s: float = 15.0) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._thread.join(timeout=2)
        self._handle.close()


class Observer(Child):
    """``python -m services.two_hosts observe`` on the board: its JSON lines, as events."""

    def __init__(self, *args: Any, **kwargs: Any):
        self.events: list[dict[str, Any]] = []
        super().__init__(*args, keep=False, **kwargs)

    def on_line(self, t: float, line: str) -> None:
        if not line.startswith("{"):
            return
        try:
            event = json.loads(line)
        except json.JSONDecodeError:
            return
        with self._cond:
            self.events.append(event)
            self._cond.notify_all()

    def wait_event(self, kind: str, after_ns: int, timeout_s: float, check: Any = None) -> dict[str, Any] | None:
        """The first event of ``kind`` stamped after ``after_ns`` (wall clock), or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._cond:
                for event in self.events:
                    if event["e"] == kind and event["t"] > after_ns:
                        return event
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))
            self.check()
            if check is not None:
                check()

    def snapshot(self) -> list[dict[str, Any]]:
        with self._cond:
            return list(self.events)


# --------------------------------------------------------------------------- the observer


def observe(args: argparse.Namespace) -> int:
    """Subscribe scene, target, shift and joint state on the board's router and print one JSON
    line per event (``t``: wall clock, ns): scene (its window's end), target, shift (arrival on
    the board), exec (the first joint state in mode shift that names the shift's cycle, or
    from an actuator that names none, stamped after the shift's arrival: the tick that wrote its
    first goal), mode (a change of the actuator's mode)."""
    from common.bus import open_session, safe_callback, stop_on_signals
    from common.cli import bus_config
    from common.codec import unpack
    from common.keys import Keys
    from common.messages import GazeShift, GazeTarget, JointState, SceneObservation

    bus = bus_config(args)
    keys = Keys(bus.robot)
    lock = threading.Lock()
    pending: list[tuple[int, int]] = []  # (cycle, arrival ns) of shifts not executed yet
    last_mode: list[str] = [""]

    def emit(**event: Any) -> None:
        with lock:
            print(json.dumps(event), flush=True)

    # (stamp, arrival) of the sensor messages, colour and audio: perception's clock advances with both
    frames: deque[tuple[int, int]] = deque(maxlen=3000)

    def on_sensor(sample: Any) -> None:
        try:  # only the stamp is read: no image is decoded
            frames.append((int(unpack(sample.payload.to_bytes())["stamp_ns"]), time.time_ns()))
        except Exception as exc:  # a callback never raises
            log.warning("sensor message without a stamp on %s: %s", sample.key_expr, exc)

    def on_scene(m: SceneObservation, _key: str) -> None:
        w2s = m.timings_ms.get("window_to_scene")
        # the window closed on the wall clock when the first sensor message stamped past its end left the board
        closed = next((t for stamp, t in list(frames) if stamp >= m.window_end_ns), None)
        emit(
            e="scene", cycle=m.cycle, t=time.time_ns(), end=m.window_end_ns, closed=closed, w2s=w2s, frames=len(frames)
        )

    def on_target(m: GazeTarget, _key: str) -> None:
        emit(e="target", cycle=m.cycle, t=time.time_ns(), point=m.point_3d is not None)

    def on_shift(m: GazeShift, _key: str) -> None:
        t = time.time_ns()
        with lock:
            pending.append((m.cycle, t))
        emit(e="shift", cycle=m.cycle, t=t)

    def on_joint(m: JointState, _key: str) -> None:
        if m.mode != last_mode[0]:
            last_mode[0] = m.mode
            emit(e="mode", mode=m.mode, t=m.stamp_ns)
        if m.mode != "shift":
            return
        with lock:
            if m.cycle is not None:  # the state names the shift it executes
                done = [p for p in pending if p[0] <= m.cycle]
                if not done or done[-1][0] != m.cycle:
                    return
                pending[:] = [p for p in pending if p[0] > m.cycle]
            else:  # an actuator whose states name no cycle: the newest shift that arrived before it
                done = [p for p in pending if p[1] <= m.stamp_ns]
                if not done:
                    return
                pending[:] = [p for p in pending if p[1] > m.stamp_ns]
        cycle, arrived = done[-1]  # a newer shift replaces an older one not yet taken
        emit(e="exec", cycle=cycle, t=m.stamp_ns, shift_t=arrived, superseded=[c for c, _ in done[:-1]])

    session = open_session(bus)
    stop = threading.Event()
    try:
        for topic, kind, handler in (
            ("scene", SceneObservation, on_scene),
            ("target", GazeTarget, on_target),
            ("shift", GazeShift, on_shift),
            ("joint_state", JointState, on_joint),
        ):
            session.declare_subscriber(keys.topic(topic), safe_callback(topic, kind, handler))
        for topic in ("color", "audio"):
            session.declare_subscriber(keys.topic(topic), on_sensor)
        print("observing", flush=True)
        with stop_on_signals(stop.set):
            stop.wait()
    finally:
        session.close()
    return 0


# --------------------------------------------------------------------------- configuration


def write_setup(folder: Path, endpoint_ip: str, depth_decimation: int | None = None) -> dict[str, Path]:
    """Test credentials, the board's, PC's and observer's config files in ``folder``.

    The board's router reads ``deploy/zenoh/credentials.txt`` relative to where it starts, so the
    board starts in ``folder``, which holds that file (random passwords for board, pc, viewer)."""
    zenoh_dir = folder / "deploy" / "zenoh"
    zenoh_dir.mkdir(parents=True)
    (folder / "deploy" / "robots").symlink_to(REPO / "deploy" / "robots")  # robot files, found from there too
    passwords = {user: secrets.token_hex(12) for user in ("board", "pc", "viewer")}
    (zenoh_dir / "credentials.txt").write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    for user, password in passwords.items():
        (folder / f"{user}.password").write_text(password + "\n")
    board = yaml.safe_load((REPO / "deploy" / "config" / "board.yaml").read_text())
    pc = yaml.safe_load((REPO / "deploy" / "config" / "pc.yaml").read_text())
    from simulation import DEMO_SCENARIO

    board["bus"] |= {"connect": [f"tcp/127.0.0.1:{PORT}"], "password_file": str(folder / "board.password")}
    board["bus"]["shared_memory"] = False
    # rendered before the clock starts, then played in real time and looped: a camera takes no
    # core of the board's host (rendering takes about one, and the namespaces share two)
    capture = {"source": "scenario", "scenario": str(DEMO_SCENARIO), "realtime": True, "loop": True, "prerender": True}
    board["capture"] |= capture
    if depth_decimation is not None:
        board["capture"]["depth_decimation"] = depth_decimation
    # the servo simulator's pty; every control tick's state is published (the end of the latency)
    board["actuator"] = {"backend": "feetech", "port": str(folder / "servo"), "state_rate_hz": 1000.0}
    pc["bus"] |= {"connect": [f"tcp/{endpoint_ip}:{PORT}"], "password_file": str(folder / "pc.password")}
    pc["bus"]["shared_memory"] = False
    pc["memory"] = {**(pc.get("memory") or {}), "log_path": None}
    viewer = {
        "bus": {
            "robot": board["bus"].get("robot", "head"),
            "connect": [f"tcp/127.0.0.1:{PORT}"],
            "user": "viewer",
            "password_file": str(folder / "viewer.password"),
        }
    }
    files = {"board": folder / "board.yaml", "pc": folder / "pc.yaml", "viewer": folder / "viewer.yaml"}
    for name, data in (("board", board), ("pc", pc), ("viewer", viewer)):
        files[name].write_text(yaml.safe_dump(data, sort_keys=False))
    return files


# --------------------------------------------------------------------------- the bench


def cycle_figures(events: list[dict[str, Any]], first: int, count: int) -> dict[str, Any]:
    """Per perception cycle ``first .. first+count-1``: executed, held or lost, and the latencies."""
    scenes = {e["cycle"]: e for e in events if e["e"] == "scene"}
    targets = {e["cycle"]: e for e in events if e["e"] == "target"}
    shifts = {e["cycle"]: e for e in events if e["e"] == "shift"}
    execs = {e["cycle"]: e for e in events if e["e"] == "exec"}
    e2e, e2e_wall, lag, to_scene, to_shift, to_exec = [], [], [], [], [], []
    lost, holds = [], []
    for c in range(first, first + count):
        scene, target, ex = scenes.get(c), targets.get(c), execs.get(c)
        if scene is not None and ex is not None:
            e2e.append((ex["t"] - scene["end"]) / 1e6)
            if scene.get("closed") is not None:
                e2e_wall.append((ex["t"] - scene["closed"]) / 1e6)
                lag.append((scene["closed"] - scene["end"]) / 1e6)
            if scene.get("w2s") is not None:
                to_scene.append(scene["w2s"])
            if c in shifts:
                to_shift.append((shifts[c]["t"] - scene["end"]) / 1e6)
                to_exec.append((ex["t"] - shifts[c]["t"]) / 1e6)
        elif target is not None and not target["point"]:
            holds.append(c)
        else:
            lost.append(c)
    return {
        "cycles": count,
        "lost_cycles": len(lost),
        "lost": lost,
        "holds": holds,
        "end_to_end_ms": percentiles(e2e),
        # the same from the moment the window's first later sensor message left the capture (wall clock):
        # what the loop adds when the rendered camera runs behind its own stamps
        "closed_to_exec_ms": percentiles(e2e_wall),
        "sensor_lag_ms": percentiles(lag),
        "stages_ms": {
            "window_to_scene": percentiles(to_scene),  # perception's own figure
            "window_to_shift_on_board": percentiles(to_shift),
            "shift_on_board_to_exec": percentiles(to_exec),
        },
    }


def _wall_ns() -> int:
    return time.time_ns()


def two_hosts_bench(
    cycles: int = 100,
    link_mbit_s: float = 20.0,
    *,
    cut_s: float = 10.0,
    router_restart: bool = True,
    out_dir: str | os.PathLike[str] = "out/bench/two-hosts",
    start_timeout_s: float = 240.0,
    back_timeout_s: float = 60.0,
    depth_decimation: int | None = None,
) -> dict[str, Any]:
    """The system across two namespaces (see the module doc): the figures of ``cycles``
    perception cycles over a link shaped to ``link_mbit_s``, then the cable cut for ``cut_s``
    seconds (0: not done) and the board's router restarted (``router_restart``);
    ``depth_decimation`` overrides deploy/config/board.yaml's (None: as there). Returns the
    figures; RgsError when namespaces cannot be made or a service dies. Logs go to ``out_dir``."""
    reason = unavailable()
    if reason:
        raise RgsError(f"two hosts: {reason}")
    if cycles < 1:
        raise ConfigError("cycles must be at least 1")
    logs = Path(out_dir)
    logs.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    children: list[Child] = []
    with tempfile.TemporaryDirectory(prefix="rgs-two-hosts-") as tmp, TwoHosts() as hosts:
        folder = Path(tmp)
        files = write_setup(folder, BOARD_IP, depth_decimation)
        files_used = {name: yaml.safe_load(path.read_text()) for name, path in files.items()}
        hosts.shape(link_mbit_s)
        py = [sys.executable, "-m", "services"]
        try:
            sim = Child(
                "servo-sim",
                [
                    *hosts.exec_prefix("board"),
                    *py,
                    "servo-sim",
                    "--protocol",
                    "feetech",
                    "--link",
                    str(folder / "servo"),
                ],
                logs / "servo-sim.log",
            )
            children.append(sim)
            if sim.wait_line("/dev/", 0.0, 30.0) is None:
                sim.check()
                raise RgsError(f"servo-sim did not start (see {sim.log_file})")
            router_json = REPO / "deploy" / "zenoh" / "board-router.json5"
            board = Child(
                "board",
                [
                    *hosts.exec_prefix("board"),
                    *py,
                    *("up", "--profile", "board", "--config", str(files["board"])),
                    *("--zenoh-config", str(router_json), "--listen", f"tcp/0.0.0.0:{PORT}"),
                ],
                logs / "board.log",
                cwd=folder,
            )
            children.append(board)
            if board.wait_line("started router", 0.0, 60.0) is None:
                board.check()
                raise RgsError(f"the board's router did not start (see {board.log_file})")
            observer = Observer(
                "observer",
                [
                    *hosts.exec_prefix("board"),
                    *py[:2],
                    "services.two_hosts",
                    "observe",
                    "--config",
                    str(files["viewer"]),
                ],
                logs / "observer.log",
            )
            children.append(observer)
            pc = Child(
                "pc",
                [*hosts.exec_prefix("pc"), *py, "up", "--profile", "pc", "--config", str(files["pc"])],
                logs / "pc.log",
            )
            children.append(pc)

            def check() -> None:
                for child in children:
                    child.check()

            print(f"[two-hosts] {hosts.board_ns} / {hosts.pc_ns}, link {link_mbit_s:g} Mbit/s: waiting", flush=True)
            first_exec = observer.wait_event("exec", 0, start_timeout_s, check)
            if first_exec is None:
                raise RgsError(f"no gaze shift executed on the board in {start_timeout_s:.0f} s (logs in {logs})")
            # measure from the first window that closes from now on
            mark = _wall_ns()
            first_scene = observer.wait_event("scene", mark, 30.0, check)
            if first_scene is None:
                raise RgsError("perception published no scene after the first shift")
            first = first_scene["cycle"] + 1
            tx0, t0 = hosts.tx_bytes("board"), time.monotonic()
            print(f"[two-hosts] loop flowing after {time.monotonic() - started:.0f} s; {cycles} cycles", flush=True)
            last_scene = _wait_cycle(observer, first + cycles - 1, check, timeout_s=cycles * 10.0 + 30.0)
            tx1, t1 = hosts.tx_bytes("board"), time.monotonic()
            # the last window's shift still crosses the link
            observer.wait_event("exec", last_scene["t"], 5.0, check)
            result = cycle_figures(observer.snapshot(), first, cycles)
            mbit = (tx1 - tx0) * 8 / (t1 - t0) / 1e6
            result |= {"board_to_pc_mbit_s": round(mbit, 2), "link_mbit_s": link_mbit_s, "seconds": round(t1 - t0, 1)}
            if cut_s > 0:
                result["cut"] = _cut(hosts, observer, cut_s, back_timeout_s, check)
            if router_restart:
                result["router_restart"] = _restart_router(board, observer, back_timeout_s, check)
        finally:
            for child in reversed(children):
                child.stop()
    result |= {
        **_settings_used(files_used),
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "total_s": round(time.monotonic() - started, 1),
    }
    result["targets"] = _verdicts(result)
    return result


def _settings_used(files: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The capture, perception and actuator settings the run had (from its config files)."""
    from common.config import load_settings
    from services.actuator.settings import Settings as ActuatorSettings
    from services.capture.settings import Settings as CaptureSettings
    from services.perception.settings import Settings as PerceptionSettings

    capture = load_settings(CaptureSettings, "capture", files["board"], env={})
    perception = load_settings(PerceptionSettings, "perception", files["pc"], env={})
    actuator = load_settings(ActuatorSettings, "actuator", files["board"], env={})
    return {
        "capture": {
            "source": f"{capture.source} (bundled demo scene, rendered ahead, looped, real time)",
            "fps": capture.fps,
            "size": [capture.width, capture.height],
            "color_encoding": capture.color_encoding,
            "depth_encoding": capture.depth_encoding,
            "depth_decimation": capture.depth_decimation,
        },
        "perception_cycle_s": perception.cycle_s,
        "perception_grace_s": perception.grace_s,
        "actuator": {
            "backend": f"{actuator.backend} on rgs servo-sim (pty)",
            "rate_hz": actuator.rate_hz,
            "hold_after_s": actuator.hold_after_s,
            "rest_after_s": actuator.rest_after_s,
        },
    }


def _wait_cycle(observer: Observer, cycle: int, check: Any, timeout_s: float) -> dict[str, Any]:
    """The scene event of perception cycle ``cycle`` (or a later one), waiting at most ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for event in observer.snapshot():
            if event["e"] == "scene" and event["cycle"] >= cycle:
                return event
        observer.wait_event("scene", _wall_ns(), 2.0, check)
    raise RgsError(f"perception did not reach cycle {cycle} in {timeout_s:.0f} s")


def _modes_between(events: list[dict[str, Any]], start_ns: int, end_ns: int) -> list[tuple[float, str]]:
    """The actuator's mode changes from ``start_ns`` to ``end_ns``: (seconds after start, mode)."""
    return [
        (round((e["t"] - start_ns) / 1e9, 2), e["mode"])
        for e in events
        if e["e"] == "mode" and start_ns <= e["t"] <= end_ns
    ]


def _cut(hosts: TwoHosts, observer: Observer, cut_s: float, timeout_s: float, check: Any) -> dict[str, Any]:
    """Pull the cable right after a shift started on the board; plug it back after ``cut_s``."""
    started = observer.wait_event("exec", _wall_ns(), 30.0, check)
    if started is None:
        raise RgsError("no shift executed before the cut")
    hosts.cut()
    cut_ns = _wall_ns()
    time.sleep(cut_s)
    hosts.restore()
    restored_ns = _wall_ns()
    back = observer.wait_event("exec", restored_ns, timeout_s, check)
    events = observer.snapshot()
    last_shift = max((e["t"] for e in events if e["e"] == "shift" and e["t"] <= cut_ns), default=cut_ns)
    modes = _modes_between(events, cut_ns, back["t"] if back else _wall_ns())
    return {
        "cut_s": cut_s,
        "cut_after_shift_ms": round((cut_ns - started["t"]) / 1e6, 1),
        # the actuator's modes while the PC was unreachable, seconds after its last shift
        "modes_after_last_shift_s": [(round(t + (cut_ns - last_shift) / 1e9, 2), m) for t, m in modes],
        "shifts_on_board_during_cut": sum(1 for e in events if e["e"] == "shift" and cut_ns < e["t"] < restored_ns),
        "restored_to_shift_s": round((back["t"] - restored_ns) / 1e9, 2) if back else None,
        "resumed": back is not None,
    }


def _restart_router(board: Child, observer: Observer, timeout_s: float, check: Any) -> dict[str, Any]:
    """Kill the board's router (SIGKILL, a crash); ``rgs up`` starts it again."""
    pids = [line.split("pid ")[1].rstrip(")") for _, line in board.lines if line.startswith("started router (pid ")]
    if not pids:
        raise RgsError("the board's router pid is unknown")
    if observer.wait_event("exec", _wall_ns(), 30.0, check) is None:
        raise RgsError("no shift executed before the router restart")
    killed = time.monotonic()
    os.kill(int(pids[-1]), signal.SIGKILL)
    killed_ns = _wall_ns()
    back_at = board.wait_line("started router", killed, timeout_s)
    if back_at is None:
        return {"router_back_s": None, "router_back_to_shift_s": None, "resumed": False}
    back_ns = killed_ns + round((back_at - killed) * 1e9)
    shift = observer.wait_event("exec", back_ns, timeout_s, check)
    return {
        "router_back_s": round(back_at - killed, 2),  # kill -> new router listening (rgs up's backoff)
        "router_back_to_shift_s": round((shift["t"] - back_ns) / 1e9, 2) if shift else None,
        "resumed": shift is not None,
    }


def _verdicts(result: dict[str, Any]) -> dict[str, Any]:
    p95 = result["end_to_end_ms"]["p95"]
    out: dict[str, Any] = {
        "end_to_end_p95_le_80_ms": p95 is not None and p95 <= TARGETS["end_to_end_p95_ms"],
        "no_lost_cycles": result["lost_cycles"] == 0,
        "board_to_pc_le_15_mbit_s": result["board_to_pc_mbit_s"] <= TARGETS["board_to_pc_mbit_s"],
    }
    if "cut" in result:
        back = result["cut"]["restored_to_shift_s"]
        out["link_back_to_gaze_le_5_s"] = back is not None and back <= TARGETS["back_to_gaze_s"]
    if "router_restart" in result:
        back = result["router_restart"]["router_back_to_shift_s"]
        out["router_back_to_gaze_le_5_s"] = back is not None and back <= TARGETS["back_to_gaze_s"]
    return out


def format_result(result: dict[str, Any]) -> str:
    e2e = result["end_to_end_ms"]
    lines = [
        f"two hosts over a {result['link_mbit_s']:g} Mbit/s link: {result['cycles']} cycles, "
        f"{result['lost_cycles']} lost, {len(result['holds'])} held",
        f"  window end -> shift's first servo goal: p50 {e2e['p50']} ms, p95 {e2e['p95']} ms, max {e2e['max']} ms",
        "  window's next sensor message sent -> first servo goal: p50 {p50} ms, p95 {p95} ms".format(
            **result["closed_to_exec_ms"]
        ),
        "  rendered camera behind its stamps: p50 {p50} ms, p95 {p95} ms".format(**result["sensor_lag_ms"]),
    ]
    for stage, p in result["stages_ms"].items():
        lines.append(f"    {stage:<26} p50 {p['p50']} p95 {p['p95']} (n={p['n']})")
    lines.append(f"  board -> PC: {result['board_to_pc_mbit_s']} Mbit/s on the veth")
    if "cut" in result:
        cut = result["cut"]
        lines.append(
            f"  cable out {cut['cut_s']:g} s: actuator modes {cut['modes_after_last_shift_s']}; "
            f"link back -> next shift executed {cut['restored_to_shift_s']} s"
        )
    if "router_restart" in result:
        rr = result["router_restart"]
        lines.append(
            f"  router killed: back after {rr['router_back_s']} s; router back -> next shift executed "
            f"{rr['router_back_to_shift_s']} s"
        )
    lines.append("  targets: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in result["targets"].items()))
    return "\n".join(lines)


# --------------------------------------------------------------------------- command line


@contextmanager
def _guard() -> Iterator[None]:
    try:
        yield
    except RgsError as exc:
        print(f"two-hosts: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def main(argv: list[str] | None = None) -> int:
    from common.cli import bus_flags
    from common.logging_setup import setup_logging

    parser = argparse.ArgumentParser(prog="python -m services.two_hosts", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command")
    sub.add_parser("observe", parents=[bus_flags()], help="print the loop's events on the board's router")
    parser.add_argument("--cycles", type=int, default=100, help="perception cycles measured (default 100)")
    parser.add_argument("--link-mbit-s", type=float, default=20.0, help="link rate, Mbit/s (default 20)")
    parser.add_argument("--cut-s", type=float, default=10.0, help="cable out for this long after the cycles; 0: no cut")
    parser.add_argument(
        "--depth-decimation", type=int, help="capture's depth decimation (default: deploy/config/board.yaml's)"
    )
    parser.add_argument("--no-router-restart", action="store_true", help="do not restart the board's router")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"JSON result (default {DEFAULT_OUT}); logs beside it")
    parser.add_argument("--json", action="store_true", help="also print the result as JSON")
    args = parser.parse_args(argv)
    setup_logging(getattr(args, "log_level", None))
    with _guard():
        if args.command == "observe":
            return observe(args)
        out = Path(args.out)
        result = two_hosts_bench(
            args.cycles,
            args.link_mbit_s,
            cut_s=args.cut_s,
            router_restart=not args.no_router_restart,
            out_dir=out.with_suffix(""),
            depth_decimation=args.depth_decimation,
        )
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2) + "\n")
        print(format_result(result))
        print(f"wrote {out}")
        if args.json:
            print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
