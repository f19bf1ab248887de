"""One-shot perception for ``rgs perceive``: one image (+ depth) → a scene; one WAV → speech."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import ConfigError
from common.geometry import PinholeCamera
from common.messages import ColorFrame, DepthFrame, SceneObservation, to_plain

RAW_ENCODINGS = {".jpg": "jpeg", ".jpeg": "jpeg", ".png": "png"}


def read_image(path: str) -> tuple[np.ndarray, bytes, str]:
    """(RGB array, bytes to send, encoding): JPEG/PNG files travel as they are."""
    import cv2

    data = Path(path).read_bytes() if Path(path).is_file() else b""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if bgr is None:
        raise ConfigError(f"--image {path}: not a readable image")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    encoding = RAW_ENCODINGS.get(Path(path).suffix.lower())
    if encoding is None:
        return rgb, rgb.tobytes(), "rgb8"
    return rgb, data, encoding


def read_depth(path: str, depth_scale: float) -> tuple[np.ndarray, float]:
    """(uint16 depth, metres per unit) from a 16-bit PNG or a .npy file (uint16, or float metres)."""
    import cv2

    if not Path(path).is_file():
        raise ConfigError(f"--depth {path} is not a file")
    if path.endswith(".npy"):
        arr = np.load(path)
        if np.issubdtype(arr.dtype, np.floating):
            metres = np.where(np.isfinite(arr) & (arr > 0), arr, 0.0)
            return np.clip(np.round(metres / 0.001), 0, 65535).astype(np.uint16), 0.001
        return arr.astype(np.uint16), depth_scale
    raw = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if raw is None or raw.ndim != 2:
        raise ConfigError(f"--depth {path}: expected a single-channel 16-bit image")
    return raw.astype(np.uint16), depth_scale


def camera_for(
    args: argparse.Namespace, width: int, height: int, default: PinholeCamera | None = None
) -> PinholeCamera:
    from services.perception.camera import robot_camera

    cam = default or robot_camera()
    cam = cam.scaled(width, height)
    return replace(
        cam,
        fx=args.fx or cam.fx,
        fy=args.fy or args.fx or cam.fy,
        cx=args.cx if args.cx is not None else cam.cx,
        cy=args.cy if args.cy is not None else cam.cy,
    )


def scene_of_frame(builder: Any, color: ColorFrame, depth: DepthFrame | None) -> SceneObservation:
    """Run a CycleBuilder over one frame and close its window."""
    if depth is not None:
        builder.add_depth(depth)
    builder.add_color(color)
    scenes = builder.tick(color.stamp_ns + int((builder.settings.cycle_s + builder.settings.grace_s) * 1e9) + 1)
    return scenes[0]


def perceive_image(args: argparse.Namespace) -> dict[str, Any]:
    from services.perception.cycle import CycleBuilder
    from services.perception.settings import Settings as PerceptionSettings

    settings = PerceptionSettings()
    settings.speech.enabled = False
    settings.models = settings.models.model_copy(
        update={k: getattr(args, k) for k in ("faces", "objects", "object_model") if getattr(args, k, None)}
    )
    if args.sample:
        from services.perception.samples import render_sample

        sample = render_sample()
        rgb, data, encoding = sample.rgb, sample.rgb.tobytes(), "rgb8"
        raw_depth, scale, default, name = sample.depth_raw, sample.depth_scale, sample.camera, "sample"
    else:
        rgb, data, encoding = read_image(args.image)
        raw_depth, scale = read_depth(args.depth, args.depth_scale) if args.depth else (None, args.depth_scale)
        default, name = None, Path(args.image).stem
    h, w = rgb.shape[:2]
    builder = CycleBuilder(settings, camera=camera_for(args, w, h, default))
    stamp = 1
    color = ColorFrame(index=0, stamp_ns=stamp, width=w, height=h, encoding=encoding, data=data)
    depth = None
    if raw_depth is not None:
        depth = DepthFrame(
            index=0,
            stamp_ns=stamp,
            width=raw_depth.shape[1],
            height=raw_depth.shape[0],
            depth_scale=scale,
            data=raw_depth.astype("<u2").tobytes(),
        )
    scene = scene_of_frame(builder, color, depth)
    builder.close()
    out = Path(args.out) if args.out else Path("out/perceive") / f"{name}_marked.jpg"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(scene.image or b"")
    plain = to_plain(scene)
    plain.pop("image")
    plain["marked_image"] = str(out)
    return plain


def perceive_audio(args: argparse.Namespace) -> dict[str, Any]:
    """One WAV file through the service's own speech path (``speech.transcribe_recording``):
    voice activity, recognition gated by it, noise suppression and the combined language
    model, with ``--vocabulary`` as the scene's words."""
    from common.audio import read_wav
    from services.perception.speech import SpeechSettings, transcribe_recording

    if not Path(args.audio).is_file():
        raise ConfigError(f"--audio {args.audio} is not a file")
    pcm, sr = read_wav(args.audio)
    vocabulary = [w.strip() for w in (args.vocabulary or "").split(",") if w.strip()]
    options: dict[str, Any] = {"asr_wait_s": 30.0}
    if getattr(args, "asr", None):
        options["asr"] = args.asr
    if getattr(args, "language_model", None):
        options["language_model"] = args.language_model
    heard = transcribe_recording(pcm, sr, SpeechSettings(**options), vocabulary)
    return {
        "audio": args.audio,
        "sample_rate": sr,
        "duration_s": round(len(pcm) / sr, 3),
        "segments": [list(s) for s in heard.segments],
        "texts": [{"text": text, "start_s": round(start, 3)} for text, start in heard.texts],
        "transcript": heard.transcript,
    }
