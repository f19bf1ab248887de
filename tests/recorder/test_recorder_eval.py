"""``rgs eval replay``'s reading of a recording: the cycle decisions, not the reflex and pursuit
targets the reasoner publishes between cycles under the same cycle number."""

from __future__ import annotations

import time

from common.bus import open_node
from common.messages import GazeTarget
from services.recorder.evaluate import agree, recorded_decisions
from services.recorder.record import start_recording


def _target(cycle: int, source: str, mark: int, label: str, point: tuple[float, float, float]) -> GazeTarget:
    return GazeTarget(
        cycle=cycle, mark=mark, category="person", label=label, source=source, point_3d=point, reason=source
    )


def test_the_recorded_decision_of_a_cycle_is_its_cycle_decision_not_a_later_reflex(bus_config, tmp_path):
    path = tmp_path / "decisions.mcap"
    sent = [
        _target(4, "rules", 1, "alice", (1.2, 0.3, 0.1)),
        _target(4, "reflex", 2, "bob", (1.3, -0.4, 0.1)),  # between cycles, after the decision
        _target(5, "hold", 1, "alice", (1.2, 0.3, 0.1)),
        _target(5, "pursuit", 1, "alice", (1.25, 0.32, 0.1)),
        _target(6, "reflex", 2, "bob", (1.3, -0.4, 0.1)),  # a reflex alone: no cycle decision
    ]
    handle = start_recording(bus_config, path, info_timeout_s=0.1)
    try:
        with open_node(bus_config, "reasoner") as node:
            pub = node.publisher("target", GazeTarget)
            assert pub.wait_for_subscribers(10.0)
            for target in sent:
                pub.put(target)
            key = node.key("target")
            deadline = time.monotonic() + 10
            while handle.session.recorder.counts.recorded.get(key, 0) < len(sent) and time.monotonic() < deadline:
                time.sleep(0.02)
    finally:
        handle.stop()
    _, targets = recorded_decisions(path)
    assert sorted(targets) == [4, 5]
    assert (targets[4].source, targets[4].label) == ("rules", "alice")
    assert targets[5].source == "hold"
    assert agree(targets[4], sent[0]) and not agree(targets[4], sent[1])


def test_a_replay_from_a_window_start_leaves_out_what_was_stamped_before_it(recorded, make_node):
    """``rgs eval replay`` replays from the first recorded window's start (perception opens its
    windows from the first colour frame it gets): frames stamped before it are not sent."""
    from common.codec import decode
    from common.messages import ColorFrame, SceneObservation
    from services.recorder import mcap_file
    from services.recorder.evaluate import first_window_start
    from services.recorder.replay import Replayer, parse_topics

    path = recorded[0]
    stamps = [decode(s.payload, ColorFrame).stamp_ns for s in mcap_file.raw_samples(path, {"rgs/head/sensor/color"})]
    start = stamps[len(stamps) // 2]
    scenes = {
        0: SceneObservation(cycle=0, stamp_ns=stamps[0] - 1, window_start_ns=stamps[0] - 1, window_end_ns=stamps[1]),
        1: SceneObservation(cycle=1, stamp_ns=start, window_start_ns=start, window_end_ns=stamps[-1]),
    }
    assert first_window_start(path, scenes) == start  # window 0 began before the file's first frame
    got: list[ColorFrame] = []
    listener = make_node("listener")
    listener.subscribe("color", ColorFrame, lambda msg, _key: got.append(msg))
    replayer = Replayer(make_node("replay"), path, parse_topics("color"), rate=4.0)
    assert replayer.wait_for_subscribers(["color"], 5.0)
    result = replayer.run(from_stamp_ns=start)
    wanted = [s for s in stamps if s >= start]
    deadline = time.monotonic() + 10
    while len(got) < len(wanted) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert [m.stamp_ns - result.offset_ns for m in got] == wanted
    assert result.published == {"color": len(wanted)} and result.before_start == len(stamps) - len(wanted)


def test_a_replay_of_the_sampled_frames_sends_those_and_the_opening_frame(recorded, make_node):
    """``--frames sampled``: only the colour and depth frames perception sampled in the recording,
    and the first colour frame the replay sends (it opens perception's first window)."""
    from common.codec import decode
    from common.messages import ColorFrame, DepthFrame
    from services.recorder import mcap_file
    from services.recorder.evaluate import recorded_decisions
    from services.recorder.replay import Replayer, parse_topics, sampled_frames

    path = recorded[0]
    frames = [decode(s.payload, ColorFrame) for s in mcap_file.raw_samples(path, {"rgs/head/sensor/color"})]
    depths = [decode(s.payload, DepthFrame) for s in mcap_file.raw_samples(path, {"rgs/head/sensor/depth"})]
    assert sampled_frames(recorded_decisions(path)[0].values()) is None  # this traffic's scenes name no frames
    # frames whose depth frame the recorder has too (a loaded recorder may miss one)
    both = [f for f in frames if f.index in {d.index for d in depths}]
    start = both[3].stamp_ns
    chosen = {both[i].index for i in (1, 5, 6, 9)}  # both[1] lies before the start: not sent
    got: dict[str, list[int]] = {"color": [], "depth": []}
    listener = make_node("listener")
    for topic, kind in (("color", ColorFrame), ("depth", DepthFrame)):
        listener.subscribe(topic, kind, lambda msg, _key, topic=topic: got[topic].append(msg.index))
    replayer = Replayer(make_node("replay"), path, parse_topics("color,depth"), rate=4.0, frames=chosen)
    assert replayer.wait_for_subscribers(["color", "depth"], 5.0)
    result = replayer.run(from_stamp_ns=start)
    wanted = [both[i].index for i in (3, 5, 6, 9)]
    deadline = time.monotonic() + 10
    while (len(got["color"]) < 4 or len(got["depth"]) < 4) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert got == {"color": wanted, "depth": wanted}
    after = [f for f in frames + depths if f.stamp_ns >= start]  # what the recorder has of them
    assert result.published == {"color": 4, "depth": 4} and result.not_sampled == len(after) - 8


def test_a_sampled_frame_whose_depth_the_recording_lacks_gets_the_nearest_depth(bus_config, tmp_path, make_node):
    """A recorder under load may miss a depth frame perception got; replaying the sampled frames,
    the recorded depth frame nearest to the missing one is sent in its place."""
    import numpy as np

    from common.messages import ColorFrame, DepthFrame, now_ns
    from services.recorder.replay import Replayer, parse_topics

    path = tmp_path / "frames.mcap"
    t0 = now_ns()
    pixel = np.zeros((8, 8), np.uint16)
    handle = start_recording(bus_config, path, info_timeout_s=0.1)
    try:
        with open_node(bus_config, "capture") as node:
            color, depth = node.publisher("color", ColorFrame), node.publisher("depth", DepthFrame)
            assert color.wait_for_subscribers(10.0) and depth.wait_for_subscribers(10.0)
            for i in range(8):
                stamp = t0 + i * 66_000_000
                color.put(ColorFrame(index=i, stamp_ns=stamp, width=8, height=8, encoding="rgb8", data=bytes(192)))
                if i not in (3, 4):  # the recorder "missed" depth frames 3 and 4
                    depth.put(
                        DepthFrame(index=i, stamp_ns=stamp, width=8, height=8, depth_scale=0.001, data=pixel.tobytes())
                    )
            deadline = time.monotonic() + 10
            while sum(handle.session.recorder.counts.recorded.values()) < 14 and time.monotonic() < deadline:
                time.sleep(0.02)
    finally:
        handle.stop()
    got: dict[str, list[int]] = {"color": [], "depth": []}
    listener = make_node("listener")
    for topic, kind in (("color", ColorFrame), ("depth", DepthFrame)):
        listener.subscribe(topic, kind, lambda msg, _key, topic=topic: got[topic].append(msg.index))
    replayer = Replayer(make_node("replay"), path, parse_topics("color,depth"), rate=4.0, frames={0, 4, 6})
    assert replayer.wait_for_subscribers(["color", "depth"], 5.0)
    replayer.run()
    deadline = time.monotonic() + 10
    while (len(got["color"]) < 3 or len(got["depth"]) < 3) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert got == {"color": [0, 4, 6], "depth": [0, 5, 6]}  # frame 4's depth: frame 5's (3 is missing too)


def test_the_comparison_names_the_cycles_where_the_recorded_perception_ran_behind():
    """A recording made on a machine too busy for its perception: the cycles whose scene came a
    whole cycle after its window are named, so a disagreement there is read as the recording's."""
    from common.messages import SceneObservation
    from services.recorder.evaluate import compare

    S = 1_000_000_000

    def scene(cycle: int, lag_ms: float) -> SceneObservation:
        start = cycle * 3 * S // 2
        s = SceneObservation(cycle=cycle, window_start_ns=start, window_end_ns=start + 3 * S // 2)
        s.timings_ms["window_to_scene"] = lag_ms
        return s

    recorded = {c: scene(c, lag) for c, lag in enumerate([40.0, 60.0, 2100.0, 1600.0, 90.0])}
    targets = {c: _target(c, "rules", 1, "person in blue", (1.0, 0.0, 0.1)) for c in recorded}
    report = compare(recorded, targets, recorded, targets, offset_ns=0, cycle_s=1.5)
    assert report["recorded_behind"] == [2, 3] and report["agreement"] == 1.0
    assert compare({0: scene(0, 40.0)}, {0: targets[0]}, {}, {}, 0, 1.5)["recorded_behind"] == []
