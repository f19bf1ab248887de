"""A real session: ``rgs demo`` (router, capture rendering a scenario, perception, memory, the rule
reasoner, motion, the simulated actuator) recorded by ``rgs record``, read back, replayed through the
PC services by ``rgs eval replay``, and turned into the demo video."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from common.bus import free_local_endpoint
from services.recorder import mcap_file
from services.recorder.video import write_demo_video
from tests.scenes import newcomer_scene

SCENE = newcomer_scene("record-smoke")


def _log_tails(logs, lines: int = 15) -> str:
    """The last lines of the demo's perception and reasoner logs (what a failed run says)."""
    out = []
    for name in ("perception", "reasoner"):
        path = logs / f"{name}.log"
        if path.is_file():
            out.append(f"--- {name}.log\n" + "\n".join(path.read_text(errors="replace").splitlines()[-lines:]))
    return "\n".join(out)


@pytest.mark.slow
def test_a_recorded_demo_opens_in_foxglove_and_replays_to_the_same_decisions(tmp_path, view_schemas, pb_class):
    scenario = tmp_path / "scene.yaml"
    scenario.write_text(SCENE)
    endpoint = free_local_endpoint()
    path = tmp_path / "demo.mcap"
    demo = subprocess.Popen(
        [sys.executable, "-m", "services", "demo", "--scenario", str(scenario), "--out", str(tmp_path / "demo")]
        + ["--listen", endpoint, "--no-record"]  # recorded here by rgs record instead
        # rendered before the clock starts: what is tested is the recording and its replay, and on a
        # loaded machine the real-time renderer stalled for seconds (windows without frames)
        + ["--prerender"],
        stdout=subprocess.PIPE,
        text=True,
    )
    rec = None
    try:
        for line in demo.stdout:  # the demo's first lines, up to its router's
            if "listening on" in line:
                break
        rec = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "services",
                "record",
                "--out",
                str(path),
                "--duration",
                "600",
                "--connect",
                endpoint,
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert '"recording"' in rec.stdout.readline()
        demo.communicate(timeout=280)
    finally:
        if rec is not None:
            rec.terminate()
            rec.communicate(timeout=30)
        demo.kill()
    assert rec is not None and demo.returncode == 0 and rec.returncode == 0, _log_tails(tmp_path / "demo" / "logs")
    counts = {c["topic"]: c for c in mcap_file.channels(path)}
    cycles = counts["rgs/head/perception/scene"]["messages"]  # one scene per cycle (gaze/target also has reflexes)
    assert cycles >= 4
    for topic, schema in view_schemas.items():
        if topic == "/head/audio" and topic not in counts:
            continue
        assert counts[topic]["schema"] == schema and counts[topic]["messages"] >= cycles, topic
    with path.open("rb") as f:
        for schema, _ch, message in make_reader(f).iter_messages(topics=["/head/marked"]):
            image = pb_class(schema).FromString(message.data)
            assert cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR) is not None
    video = write_demo_video(path, tmp_path / "demo.mp4")
    assert video["frames"] > 10

    result = subprocess.run(
        [sys.executable, "-m", "services", "eval", "replay", str(path), "--out", str(tmp_path / "eval")],
        capture_output=True,
        text=True,
        timeout=280,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads((tmp_path / "eval" / "replay_eval.json").read_text())
    assert report["cycles"] == cycles
    # the replay runs the PC services on the recorded sensors, analysing the frames the recorded
    # perception sampled (every_frame): the decisions come back, but for the cycles where the
    # recorded perception itself ran a cycle or more behind its camera (recorded_behind), whose
    # decisions are not what the frames show
    behind = set(report["recorded_behind"])
    kept_up = [r for r in report["rows"] if r["cycle"] not in behind]
    assert len(kept_up) >= cycles - 1, report["recorded_behind"]
    agreement = sum(r["agree"] for r in kept_up) / len(kept_up)
    assert agreement >= 0.95, [r for r in kept_up if not r["agree"]]
