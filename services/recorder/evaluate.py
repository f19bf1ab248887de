"""``rgs eval replay FILE.mcap``: re-run the PC services on a recorded session and compare decisions.

A router and the PC services (perception, memory, reasoner with the rule reasoner, motion) start
as child processes, as ``rgs up --profile pc`` starts them; the recording's sensor traffic is
replayed into them (``services.recorder.replay``) and the new gaze targets are compared with the
recorded ones cycle by cycle. Cycles are matched by their windows: a new scene's window end,
moved back by the replay's stamp offset, lies within half a cycle of the recorded one. Two
decisions agree when both hold, or both chose a target of the same category whose 3-D points lie
within ``tolerance_m`` (without 3-D points: the same mark and label). The replay starts at the
first recorded window's start (``first_window_start``): perception opens its first window at the
first colour frame it gets and chains the others from it, so the replayed windows hold the
recorded windows' frames instead of windows shifted by when the recorder happened to start, and
(``frames="sampled"``, the default) perception is given only the frames it sampled in the
recorded session, so it analyses the same ones (``replay.sampled_frames``); it runs with
``every_frame`` then, so a frame that comes while it is busy waits for it instead of replacing
the one before (live it would: the newest frame wins). Only the cycle decisions
are compared (sources ``rules``, ``vlm``, ``hold``): the reasoner's reflex and pursuit targets
between cycles carry the cycle of the tracks they came from, and which of them lands after the
cycle decision depends on arrival timing, not on the recorded data.
"""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from common.errors import DecodeError, RgsError
from common.messages import GazeTarget, SceneObservation
from services.recorder import mcap_file
from services.recorder.replay import topic_of_key

log = logging.getLogger(__name__)
PC_SERVICES = ("perception", "memory", "reasoner", "motion")


def recorded_decisions(path: str | Path) -> tuple[dict[int, SceneObservation], dict[int, GazeTarget]]:
    """The recorded scenes and gaze targets of a file, by cycle."""
    keys = {c["topic"] for c in mcap_file.channels(path) if topic_of_key(c["topic"]) in ("scene", "target")}
    scenes: dict[int, SceneObservation] = {}
    targets: dict[int, GazeTarget] = {}
    for sample in mcap_file.raw_samples(path, keys):
        try:
            from common.codec import decode

            message = decode(sample.payload, None, sample.key)
        except DecodeError as exc:
            log.warning("recorded decision unreadable: %s", exc)
            continue
        if isinstance(message, SceneObservation):
            scenes[message.cycle] = message
        elif isinstance(message, GazeTarget) and message.is_cycle_decision:
            targets[message.cycle] = message
    return scenes, targets


def first_window_start(path: str | Path, scenes: dict[int, SceneObservation]) -> int | None:
    """The start (recorded stamp) of the first recorded window that began after the recording's
    first colour frame: perception opens its first window at the first colour frame it gets and
    chains the next ones from it, so a replay from there gives it the recorded windows."""
    from services.recorder.replay import first_color_frame

    frame = first_color_frame(path)
    if frame is None:
        return None
    first_frame = frame.stamp_ns
    starts = [s.window_start_ns for s in scenes.values() if s.window_start_ns and s.window_start_ns >= first_frame]
    return min(starts) if starts else None


def agree(a: GazeTarget | None, b: GazeTarget | None, tolerance_m: float = 0.25) -> bool:
    """Whether two decisions for one cycle agree (see the module doc)."""
    if a is None or b is None:
        return False
    if a.mark is None or b.mark is None:
        return a.mark is None and b.mark is None
    if a.category != b.category:
        return False
    if a.point_3d is not None and b.point_3d is not None:
        return sum((x - y) ** 2 for x, y in zip(a.point_3d, b.point_3d, strict=True)) ** 0.5 <= tolerance_m
    return a.mark == b.mark and a.label == b.label


def match_cycles(
    recorded: dict[int, SceneObservation], replayed: dict[int, SceneObservation], offset_ns: int, cycle_s: float
) -> dict[int, int]:
    """Recorded cycle -> replayed cycle whose window ends within half a cycle of it."""
    out: dict[int, int] = {}
    half = cycle_s / 2 * 1e9
    ends = {c: s.window_end_ns - offset_ns for c, s in replayed.items() if s.window_end_ns}
    for cycle, scene in recorded.items():
        if not scene.window_end_ns or not ends:
            if cycle in replayed:
                out[cycle] = cycle
            continue
        best = min(ends, key=lambda c: abs(ends[c] - scene.window_end_ns))
        if abs(ends[best] - scene.window_end_ns) <= half:
            out[cycle] = best
    return out


def recorded_behind(scenes: dict[int, SceneObservation], cycle_s: float) -> list[int]:
    """The recorded cycles whose scene came a whole cycle or more after its window ended (the
    recorded perception's own ``window_to_scene``): there it ran behind its camera, on a machine
    too busy for it, and its decisions are not what the frames show; a replay that disagrees
    there says more about the recording than about the services."""
    late_ms = cycle_s * 1e3
    return sorted(c for c, s in scenes.items() if s.timings_ms.get("window_to_scene", 0.0) >= late_ms)


def compare(
    rec_scenes: dict[int, SceneObservation],
    rec_targets: dict[int, GazeTarget],
    new_scenes: dict[int, SceneObservation],
    new_targets: dict[int, GazeTarget],
    offset_ns: int,
    cycle_s: float,
    tolerance_m: float = 0.25,
) -> dict[str, Any]:
    """Cycle-by-cycle agreement of the new decisions with the recorded ones."""
    matched = match_cycles(rec_scenes, new_scenes, offset_ns, cycle_s)
    rows = []
    for cycle in sorted(rec_targets):
        old = rec_targets[cycle]
        new_cycle = matched.get(cycle)
        new = new_targets.get(new_cycle) if new_cycle is not None else None
        rows.append(
            {
                "cycle": cycle,
                "replayed_cycle": new_cycle,
                "recorded": {"mark": old.mark, "label": old.label, "source": old.source, "point_3d": old.point_3d},
                "replayed": None
                if new is None
                else {"mark": new.mark, "label": new.label, "source": new.source, "point_3d": new.point_3d},
                "agree": agree(old, new, tolerance_m),
            }
        )
        if not rows[-1]["agree"]:  # what each run saw, to tell a perception difference from a reasoning one
            rows[-1]["descriptions"] = {
                "recorded": rec_scenes[cycle].description if cycle in rec_scenes else None,
                "replayed": new_scenes[new_cycle].description if new_cycle in new_scenes else None,
            }
    n = len(rows)
    agreed = sum(r["agree"] for r in rows)
    return {
        "cycles": n,
        "agreed": agreed,
        "agreement": round(agreed / n, 4) if n else None,
        "unmatched": sum(r["replayed"] is None for r in rows),
        "tolerance_m": tolerance_m,
        "recorded_behind": recorded_behind(rec_scenes, cycle_s),
        "rows": rows,
    }


def _command(name: str, endpoint: str, robot: str, level: str | None, every_frame: bool = False) -> list[str]:
    """A PC service's command line (``every_frame``: perception analyses every frame it is given)."""
    perception = ["--every-frame"] if every_frame else []
    extra = {"memory": ["--no-log"], "reasoner": ["--backend", "rules"], "perception": perception, "motion": []}[name]
    cmd = [sys.executable, "-m", "services", "run", name, f"--connect={endpoint}", f"--robot={robot}", *extra]
    return cmd + (["--log-level", level] if level else [])


def run_eval_replay(
    path: str | Path,
    out: Path,
    robot: str = "head",
    rate: float = 1.0,
    start_timeout_s: float = 120.0,
    cycle_s: float = 1.5,
    tolerance_m: float = 0.25,
    log_level: str | None = None,
    frames: str = "sampled",
) -> dict[str, Any]:
    """Start router + PC services, replay ``path``'s sensors into them, compare the decisions
    (``frames``: ``sampled``, the frames perception sampled in the recording when its scenes name
    them, else all of them; ``all``)."""
    from common.bus import free_local_endpoint, open_node, wait_for_service
    from common.config import BusConfig
    from common.process import start_child, stop_all
    from services.recorder.replay import SENSOR, Replayer, sampled_frames

    rec_scenes, rec_targets = recorded_decisions(path)
    if not rec_targets:
        raise RgsError(f"{path} holds no recorded gaze targets to compare with")
    only = sampled_frames(rec_scenes.values()) if frames == "sampled" else None
    if frames == "sampled" and only is None:
        log.warning("%s: no recorded scene names its sampled frames; every frame is replayed", path)
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    endpoint = free_local_endpoint()
    procs: dict[str, subprocess.Popen] = {}
    new_scenes: dict[int, SceneObservation] = {}
    new_targets: dict[int, GazeTarget] = {}
    lock = threading.Lock()
    last_change = [time.monotonic()]

    def on_message(message: Any, _key: str) -> None:
        with lock:
            if isinstance(message, SceneObservation):
                new_scenes[message.cycle] = message
            elif message.is_cycle_decision:
                new_targets[message.cycle] = message
            else:
                return
            last_change[0] = time.monotonic()

    started = time.monotonic()
    try:
        procs["router"] = start_child(
            [sys.executable, "-m", "services", "router", f"--listen={endpoint}"], "listening on"
        )
        with open_node(BusConfig(robot=robot, connect=[endpoint]), "replay") as node:
            node.subscribe("scene", SceneObservation, on_message)
            node.subscribe("target", GazeTarget, on_message)
            replayer = Replayer(node, path, SENSOR, rate, only)
            for name in PC_SERVICES:
                with (logs / f"{name}.log").open("w") as handle:
                    procs[name] = subprocess.Popen(
                        _command(name, endpoint, robot, log_level, every_frame=only is not None),
                        stdout=handle,
                        stderr=subprocess.STDOUT,
                    )
            for name in PC_SERVICES:
                deadline = time.monotonic() + start_timeout_s
                while not wait_for_service(node.session, node.keys, name, 0.5):
                    if procs[name].poll() is not None:
                        raise RgsError(f"{name} exited with {procs[name].returncode} (see {logs / (name + '.log')})")
                    if time.monotonic() > deadline or node.stopped:
                        raise RgsError(f"{name} did not come up in {start_timeout_s} s (see {logs / (name + '.log')})")
            replayer.wait_for_subscribers(("color", "depth", "audio"), 10.0)
            up_s = time.monotonic() - started
            stop = threading.Event()
            threading.Thread(target=lambda: (node.wait_until_stopped(), stop.set()), daemon=True).start()
            result = replayer.run(stop, from_stamp_ns=first_window_start(path, rec_scenes))
            # the last window still closes and is reasoned about
            quiet_s = cycle_s + 3.0
            while not stop.is_set():
                with lock:
                    done = len(new_targets) >= len(rec_targets)
                    idle = time.monotonic() - last_change[0]
                if done or idle > quiet_s:
                    break
                stop.wait(0.2)
    finally:
        stop_all(procs)
    with lock:
        report = compare(rec_scenes, rec_targets, new_scenes, new_targets, result.offset_ns, cycle_s, tolerance_m)
    report.update(
        {
            "recording": str(path),
            "frames": "all" if only is None else "sampled",
            "replay": result.summary(),
            "recorded_scenes": len(rec_scenes),
            "replayed_scenes": len(new_scenes),
            "replayed_targets": len(new_targets),
            "startup_s": round(up_s, 1),
            "seconds": round(time.monotonic() - started, 1),
        }
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / "replay_eval.json").write_text(json.dumps(report, indent=2) + "\n")
    return report
