"""``rgs demo`` (the quick start's first command) fails loudly: the real demo processes, from outside.

It exits 0 with its report and ``summary.json`` when all goes well (while any Zenoh client on
``--listen`` hears the gaze keys), non-zero naming a service that dies, non-zero when the expectation is not met,
and with one line saying what to install when no speech engine is there at all."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from tests.scenes import newcomer_scene

ROOT = Path(__file__).resolve().parents[2]
SCENE = textwrap.dedent(
    """
    name: demo-loud
    cycles: 3
    people:
      - {id: alice, head: [1.25, 0.30, 0.12]}
      - {id: ghost, head: [1.35, -0.36, 0.14], present_from: 50}
    objects:
      - {id: cup, label: red cup, position: [0.65, -0.12, -0.25]}
    events:
      - {cycle: 1, actor: alice, action: speak, text: "hello robot"}
    """
)
NEVER_THERE = "expect: {t0: 0, target: ghost}\n"  # ghost enters after the run
NEWCOMER = newcomer_scene("demo-newcomer")


def _scenario(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "scene.yaml"
    path.write_text(SCENE + extra)
    return path


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class Demo:
    """``rgs demo`` as a child process whose output lines are collected as they come."""

    def __init__(self, *args: str, env: dict[str, str] | None = None) -> None:
        cmd = [sys.executable, "-m", "services", "demo", *args]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env or dict(os.environ)
        )
        self.lines: list[str] = []
        self.err: list[str] = []
        self.changed = threading.Condition()
        threading.Thread(target=self._read, args=(self.proc.stdout, self.lines), daemon=True).start()
        threading.Thread(target=self._read, args=(self.proc.stderr, self.err), daemon=True).start()

    def _read(self, stream, into: list[str]) -> None:
        for line in stream:
            with self.changed:
                into.append(line)
                self.changed.notify_all()

    def wait_line(self, text: str, timeout_s: float = 180.0) -> str:
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while True:
                found = next((ln for ln in self.lines if text in ln), None)
                if found is not None:
                    return found
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    raise AssertionError(
                        f"no line with {text!r}: {''.join(self.lines)[-3000:]}{''.join(self.err)[-3000:]}"
                    )
                self.changed.wait(min(left, 0.5))

    def finish(self, timeout_s: float = 240.0) -> tuple[int, str, str]:
        code = self.proc.wait(timeout_s)
        time.sleep(0.2)  # the readers' last lines
        return code, "".join(self.lines), "".join(self.err)


def _children(pid: int) -> dict[int, str]:
    """Child pids of ``pid`` with their command lines (Linux /proc)."""
    found = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            found[int(child)] = cmdline
    return found


@pytest.mark.slow
def test_demo_exits_0_with_its_summary_while_an_outside_client_hears_the_gaze_keys(tmp_path):
    import zenoh

    endpoint, out = _free_endpoint(), tmp_path / "demo"
    scenario = tmp_path / "newcomer.yaml"
    scenario.write_text(NEWCOMER)
    demo = Demo("--scenario", str(scenario), "--out", str(out), "--listen", endpoint)
    demo.wait_line("[demo] router on")
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    heard: list[str] = []
    session = zenoh.open(config)
    try:
        session.declare_subscriber("rgs/head/gaze/**", lambda sample: heard.append(str(sample.key_expr)))
        code, stdout, stderr = demo.finish()
    finally:
        session.close()
    assert code == 0, stdout[-3000:] + stderr[-3000:]
    assert "rgs/head/gaze/target" in heard and "rgs/head/gaze/shift" in heard
    assert [ln for ln in stdout.splitlines() if ln.startswith("[demo] cycle ")]  # a live line per cycle
    assert f"output written to {out.resolve()}" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "demo-newcomer" and summary["expectation_met"] is True
    assert [c["cycle"] for c in summary["cycles"]] == [0, 1, 2, 3]
    for cycle in summary["cycles"]:
        assert set(cycle["target"]) == {"mark", "label", "category", "source", "reason", "point_3d"}
        assert set(cycle["latency_ms"]) == {"perception", "reasoner", "motion", "actuator", "end_to_end"}
        assert {"code", "d_eye", "d_head"} <= set(cycle)
    assert any(c["latency_ms"]["end_to_end"] is not None for c in summary["cycles"])
    _check_report(out)
    _check_recording_and_video(out)


def _check_report(out: Path) -> None:
    """timeline.jsonl has a row per cycle with its frame, shifts planned from codes, the joints'
    CSV and plot, and the summary table."""
    rows = [json.loads(line) for line in (out / "timeline.jsonl").read_text().splitlines()]
    assert [r["cycle"] for r in rows] == [0, 1, 2, 3]
    for row in rows:
        assert row["target"]["source"] in ("rules", "hold")
        assert (out / row["frame"]).exists()
    # the motion model planned shifts from codes: a cycle's own, or the reflex layer's between cycles
    # (a newcomer the reflex already turned to is only fixated by the cycle's decision)
    codes = [r["shift"]["code"] for r in rows if "shift" in r]
    codes += [b["code"] for r in rows for b in r.get("between", []) if b["kind"] == "shift"]
    assert any(code is not None for code in codes), rows
    assert (out / "joints.png").exists() and len((out / "joints.csv").read_text().splitlines()) > 50
    assert "| cycle |" in (out / "summary.md").read_text()


def _check_recording_and_video(out: Path) -> None:
    """recording.mcap holds the scenes and decisions in channels with schemas; demo.mp4 plays."""
    import cv2
    from mcap.reader import make_reader

    with (out / "recording.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic: summary.statistics.channel_message_counts.get(c.id, 0) for c in summary.channels.values()}
    for channel in summary.channels.values():
        assert channel.schema_id in summary.schemas, channel.topic
    scene_topics = [t for t in topics if "scene" in t]
    assert scene_topics and all(topics[t] >= 3 for t in scene_topics), topics
    video = cv2.VideoCapture(str(out / "demo.mp4"))
    ok, frame = video.read()
    video.release()
    assert ok and frame.shape[0] > 0


@pytest.mark.slow
def test_a_service_killed_mid_run_fails_the_demo_naming_it(tmp_path):
    demo = Demo("--scenario", str(_scenario(tmp_path)), "--out", str(tmp_path / "demo"), "--cycles", "6", "--no-record")
    demo.wait_line("[demo] cycle 0:")
    (reasoner,) = [pid for pid, cmd in _children(demo.proc.pid).items() if " run reasoner " in cmd]
    os.kill(reasoner, signal.SIGKILL)
    code, stdout, stderr = demo.finish()
    assert code != 0, stdout[-3000:]
    assert "FAILED: reasoner exited with code -9" in stderr, stderr[-3000:]


@pytest.fixture(scope="module", autouse=True)
def unmet_demo(request, tmp_path_factory):
    """The demo of ``test_an_expectation_not_met_fails_the_demo``, started with the module when that
    test is selected: it needs nothing from the test while it runs, so it runs beside the others."""
    wanted = any(
        item.module is request.module and item.name == "test_an_expectation_not_met_fails_the_demo"
        for item in request.session.items
    )
    if not wanted:
        yield None
        return
    folder = tmp_path_factory.mktemp("unmet")
    out = folder / "demo"
    demo = Demo("--scenario", str(_scenario(folder, NEVER_THERE)), "--out", str(out), "--no-record")
    try:
        yield demo, out
    finally:
        if demo.proc.poll() is None:
            demo.proc.kill()
            demo.proc.wait()


@pytest.mark.slow
def test_an_expectation_not_met_fails_the_demo(unmet_demo):
    demo, out = unmet_demo
    code, stdout, stderr = demo.finish()
    assert code != 0, stdout[-3000:]
    assert "Expectation NOT MET" in stdout and "FAILED: the scenario's expectation is not met" in stderr
    assert json.loads((out / "summary.json").read_text())["expectation_met"] is False


def test_no_speech_engine_at_all_stops_the_demo_with_what_to_install(tmp_path):
    """No espeak-ng program on PATH and an ``espeakng_loader`` that does not import: one line, exit 2."""
    shadow = tmp_path / "shadow" / "espeakng_loader"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('espeakng_loader is not installed')\n")
    env = {**os.environ, "PATH": str(tmp_path / "empty"), "PYTHONPATH": str(shadow.parent)}
    done = subprocess.run(
        [sys.executable, "-m", "services", "demo", "--scenario", str(_scenario(tmp_path)), "--out", str(tmp_path)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stdout + done.stderr
    assert "no speech engine" in done.stderr and "espeakng-loader" in done.stderr
    assert "Traceback" not in done.stderr and "router" not in done.stdout  # nothing was started


def test_the_first_goal_of_a_shift_is_the_actuators_first_shift_state_after_it():
    from common.messages import EyePose, HeadPose, JointState
    from services.demo import first_goal_ns

    def state(t: int, mode: str) -> JointState:
        return JointState(stamp_ns=t, eye=EyePose(yaw=0, pitch=0), head=HeadPose(yaw=0, pitch=0, roll=0), mode=mode)

    states = [state(10, "fixation"), state(20, "fixation"), state(30, "shift"), state(40, "shift")]
    assert first_goal_ns(states, 15) == 30
    assert first_goal_ns(states, 35) is None  # still moving from the shift before: not told apart
    assert first_goal_ns(states, 45) is None  # no state after it


def test_the_first_goal_of_a_shift_is_the_first_shift_state_that_names_its_cycle():
    from common.messages import EyePose, HeadPose, JointState
    from services.demo import first_goal_ns

    def state(t: int, mode: str, cycle: int | None) -> JointState:
        pose = {"eye": EyePose(yaw=0, pitch=0), "head": HeadPose(yaw=0, pitch=0, roll=0)}
        return JointState(stamp_ns=t, mode=mode, cycle=cycle, **pose)

    states = [state(10, "fixation", 3), state(20, "shift", 3), state(30, "shift", 4), state(40, "fixation", 4)]
    assert first_goal_ns(states, 15, cycle=4) == 30  # the head was still moving for cycle 3: told apart now
    assert first_goal_ns(states, 15, cycle=3) == 20
    assert first_goal_ns(states, 15, cycle=5) is None  # never executed (superseded or refused)
    assert first_goal_ns(states, 25, cycle=3) is None  # a state from before the shift is none of its goals
