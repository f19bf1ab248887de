"""``rgs bench perception``: per-model and per-frame cost at 640×480, beside baselines measured
in the same run (JPEG decode of the frame; OpenCV's Haar face cascade), the time a window
takes to close (final-frame work + scene), the 3-D anchor error on synthetic depth, and speech
(voice detection cost, word error of recognition; ``audio/bench.py``).

The frame is the sample RGB-D frame (a real photograph of a person behind a table with
boxes, ray-cast depth). Each model runs on consecutive frames as it would in a stream
(tracking-mode models keep their state), after warm-up frames that are not counted.
"""

from __future__ import annotations

import itertools
import os
import platform
from collections.abc import Callable

import numpy as np

from common.benchmark import summary, timed


def _warm_timed(fn: Callable[[], object], frames: int, warmup: int = 3) -> dict[str, float]:
    """``common.benchmark.timed`` after ``warmup`` calls that are not counted."""
    for _ in range(warmup):
        fn()
    return timed(fn, frames)


def _baselines(jpeg: bytes, rgb: np.ndarray, frames: int) -> dict[str, dict[str, float]]:
    import cv2

    from services.perception.models.faces import HaarFaceDetector

    haar = HaarFaceDetector()
    buf = np.frombuffer(jpeg, np.uint8)
    return {
        "jpeg_decode": _warm_timed(lambda: cv2.imdecode(buf, cv2.IMREAD_COLOR), frames),
        "haar_faces": _warm_timed(lambda: haar.detect(rgb), frames),
    }


def _models(sample, frames: int) -> tuple[dict[str, dict[str, float]], dict[str, float]]:
    """Per-model times from the pipeline's own timings, and the per-frame totals."""
    from common.frames import depth_to_metres
    from services.perception.models.pipeline import FramePipeline

    pipeline = FramePipeline()
    pipeline.warm_up()
    depth_m = depth_to_metres(sample.depth_raw, sample.depth_scale)
    per_model: dict[str, list[float]] = {}
    frame_no = itertools.count()

    def one_frame() -> None:
        i = next(frame_no)
        analysis = pipeline.people(sample.rgb, 1_000_000_000 + i * 100_000_000, i)
        analysis = pipeline.finish(analysis, sample.rgb, depth_m, sample.camera)
        if i >= 3:  # the warm-up frames are not counted
            for name, ms in analysis.timings.ms.items():
                per_model.setdefault(name, []).append(ms)

    totals = _warm_timed(one_frame, frames)
    pipeline.close()
    return {k: summary(v) for k, v in per_model.items()}, totals


def _cycle_close(sample, cycles: int) -> dict[str, float]:
    """Close time of windows fed at 15 fps (as fast as the models go), from the scene's timings."""
    import cv2

    from common.messages import ColorFrame, DepthFrame
    from services.perception.cycle import CycleBuilder
    from services.perception.settings import Settings as PerceptionSettings

    settings = PerceptionSettings()
    settings.speech.enabled = False
    builder = CycleBuilder(settings, camera=sample.camera)
    builder.pipeline.warm_up()
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(sample.rgb, cv2.COLOR_RGB2BGR))
    closes: list[float] = []
    period = int(1e9 / 15)
    n_frames = int((cycles + 1) * settings.cycle_s * 15) + 1
    for i in range(n_frames):
        stamp = 1_000_000_000 + i * period
        builder.add_depth(
            DepthFrame(
                index=i,
                stamp_ns=stamp,
                width=640,
                height=480,
                depth_scale=sample.depth_scale,
                data=sample.depth_raw.tobytes(),
            )
        )
        for scene in builder.add_color(
            ColorFrame(index=i, stamp_ns=stamp, width=640, height=480, encoding="jpeg", data=jpg.tobytes())
        ):
            if scene.cycle > 0:  # cycle 0 includes loading the per-person models
                closes.append(scene.timings_ms["close"])
    builder.close()
    return summary(closes) if closes else {}


def anchor_error(n_trials: int = 20, seed: int = 0) -> dict[str, float]:
    """3-D anchor error (m) of a 12×12 cm patch at 1 m, 10% invalid depth, 4 mm noise, edge outliers."""
    from common.frames import depth_to_metres
    from services.perception.anchors import anchor
    from services.perception.samples import default_camera

    rng = np.random.default_rng(seed)
    camera = default_camera()
    errors = []
    for _ in range(n_trials):
        raw, mask, u, v, truth = synthetic_patch(camera, rng)
        a = anchor(depth_to_metres(raw, 0.001), mask, (u, v), camera)
        errors.append(float(np.linalg.norm(np.asarray(a.point_base) - truth)))
    return {
        "median_m": round(float(np.median(errors)), 5),
        "max_m": round(float(np.max(errors)), 5),
        "trials": n_trials,
    }


def synthetic_patch(
    camera, rng: np.random.Generator, distance_m: float = 1.0, invalid: float = 0.10, noise_m: float = 0.004
):
    """Depth (uint16 mm) of a fronto-parallel 12 cm square at ``distance_m`` on a wall at 2.5 m.

    10% of its pixels are invalid (0), depth has Gaussian noise, and a 2-pixel rim of its mask
    reads the wall behind (mixed pixels at the edge). Returns (raw, mask, u, v, truth_base).
    """
    from common.geometry import backproject, transform_points

    h, w = camera.height, camera.width
    z = np.full((h, w), 2.5)
    u = float(rng.uniform(200, 440))
    v = float(rng.uniform(150, 330))
    half_px = 0.06 * camera.fx / distance_m
    ys, xs = np.mgrid[0:h, 0:w]
    inside = (np.abs(xs - u) <= half_px) & (np.abs(ys - v) <= half_px)
    z[inside] = distance_m
    z += rng.normal(0, noise_m, size=z.shape)
    mask = (np.abs(xs - u) <= half_px + 2) & (np.abs(ys - v) <= half_px + 2)  # the rim is wall
    holes = mask & (rng.random((h, w)) < invalid)
    raw = np.round(z / 0.001).astype(np.uint16)
    raw[holes] = 0
    truth = transform_points(
        camera.T_base_cam, backproject(u, v, distance_m, camera.fx, camera.fy, camera.cx, camera.cy)
    )
    return raw, mask, u, v, truth


def run_bench(frames: int = 40, cycles: int = 6) -> dict:
    import cv2

    from services.perception.samples import render_sample

    sample = render_sample()
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(sample.rgb, cv2.COLOR_RGB2BGR))
    baselines = _baselines(jpg.tobytes(), sample.rgb, frames)
    models, total = _models(sample, frames)
    close = _cycle_close(sample, cycles)
    ratios = {
        "per_frame_vs_jpeg_decode": round(total["median_ms"] / baselines["jpeg_decode"]["median_ms"], 2),
        "mediapipe_faces_vs_haar": round(models["faces"]["median_ms"] / baselines["haar_faces"]["median_ms"], 3),
    }
    return {
        "resolution": [640, 480],
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
        },
        "baselines": baselines,
        "models": models,
        "per_frame_total": total,
        "ratios": ratios,
        "window_close": close,
        "anchor_error": anchor_error(),
        "speech": _speech(),
        "targets": {
            "per_frame_total_ms": 100.0,
            "scene_after_window_ms": 200.0,
            "anchor_error_m": 0.02,
        },
        "met": {
            "per_frame_total": total["median_ms"] <= 100.0,
            "window_close": bool(close) and close["median_ms"] <= 200.0,
        },
    }


def _speech() -> dict:
    from services.perception.audio.bench import bench_speech

    return bench_speech()


def format_report(r: dict) -> str:
    lines = ["perception at 640x480 (median / p99 ms):"]
    for name, s in r["baselines"].items():
        lines.append(f"  baseline {name:<14} {s['median_ms']:8.2f} {s['p99_ms']:8.2f}")
    for name, s in r["models"].items():
        lines.append(f"  model    {name:<14} {s['median_ms']:8.2f} {s['p99_ms']:8.2f}")
    t = r["per_frame_total"]
    lines.append(f"  per frame (all models)  {t['median_ms']:8.2f} {t['p99_ms']:8.2f}   target <= 100")
    if r["window_close"]:
        c = r["window_close"]
        lines.append(f"  window close -> scene   {c['median_ms']:8.2f} {c['p99_ms']:8.2f}   target <= 200 (plus grace)")
    lines.append(f"  ratios: {r['ratios']}")
    a = r["anchor_error"]
    lines.append(
        f"  anchor error at 1 m, 10% invalid: median {a['median_m'] * 100:.2f} cm, max {a['max_m'] * 100:.2f} cm (target <= 2 cm)"
    )
    s = r["speech"]
    lines.append(
        f"  speech word error: {s['asr_scene_lm']['wer']:.3f} with the scene language model, "
        f"{s['asr_default_lm']['wer']:.3f} with the default one"
    )
    lines += _recognition_lines(s.get("recognition"))
    return "\n".join(lines)


def _recognition_lines(g: dict | None) -> list[str]:
    """Recognition of the real recordings (``audio.bench.recognition``)."""
    if not g:
        return []
    out = [
        f"  recognition of real read speech ({g['recordings']} recordings, {g['words']} words; general / combined LM"
        " with the recordings' content words as scene words):"
    ]
    for cond, name in (("clean", "clean"), ("white_10db", "10 dB white"), ("pink_10db", "10 dB pink")):
        c = g[cond]
        out.append(
            f"    {name:<12} word error {c['general']['wer']:.3f} / {c['combined']['wer']:.3f}"
            f"   scene words heard {c['general']['scene_recall']:.0%} / {c['combined']['scene_recall']:.0%}"
        )
    out.append(
        f"    combined LM, default vocabulary: word error {g['clean']['combined_default_vocabulary']['wer']:.3f}"
        f" (target <= 0.25); with scene words none says: {g['clean']['combined_ood_vocabulary']['wer']:.3f}"
    )
    out.append(f"    real-time factor {g['real_time_factor']:.2f}")
    first = g.get("first_utterance")
    if first:
        out.append(
            f"    a fresh recogniser's first utterance: word error {first['wer_first']:.3f}"
            f" (the same sentences said again {first['wer_again']:.3f})"
        )
    lat = g.get("latency")
    if lat:
        a, b = lat["segment_end_to_words_s"], lat["speech_end_to_words_s"]
        if a["n"] and b["n"]:
            out.append(
                f"    end of segment -> words p50 {a['p50']:.2f} s, p95 {a['p95']:.2f} s; end of speech -> words"
                f" p50 {b['p50']:.2f} s, p95 {b['p95']:.2f} s; cycles late {lat['cycles_late']}"
            )
    return out
