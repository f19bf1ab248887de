"""The RGS recording format: a folder anyone can read without RGS.

```
recording/
  recording.json   {"format": "rgs-recording", "version": 1, "fps": 15.0,
                    "camera": {width, height, fx, fy, cx, cy, depth_scale, has_depth,
                               distortion, T_base_cam (4×4 or null), source}}
  frames.csv       index,t_s,color,depth   (file names relative to the folder; depth empty if none)
  color/000000.png (or .jpg)  RGB frames, lossless PNG by default
  depth/000000.png 16-bit PNG, the same units as depth_scale, 0 = invalid
  audio.wav        16 kHz mono int16 PCM; its first sample is at t_s = 0
  annotations.json optional: {"t0": cycle, "target": id, ...} for evaluation on real clips
```
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from common.audio import BUS_RATE, read_wav, resample
from common.errors import ConfigError
from services.capture.base import AudioBlock, CameraCalibration, RgbdFrame

FORMAT, VERSION = "rgs-recording", 1


def intrinsics_to_json(k: CameraCalibration) -> dict:
    return {
        "width": k.width,
        "height": k.height,
        "fx": k.fx,
        "fy": k.fy,
        "cx": k.cx,
        "cy": k.cy,
        "depth_scale": k.depth_scale,
        "has_depth": k.has_depth,
        "distortion": list(k.distortion),
        "T_base_cam": None if k.T_base_cam is None else np.asarray(k.T_base_cam).tolist(),
        "source": k.source,
    }


def intrinsics_from_json(d: dict) -> CameraCalibration:
    T = d.get("T_base_cam")
    return CameraCalibration(
        int(d["width"]),
        int(d["height"]),
        float(d["fx"]),
        float(d["fy"]),
        float(d["cx"]),
        float(d["cy"]),
        float(d.get("depth_scale", 0.001)),
        bool(d.get("has_depth", True)),
        list(d.get("distortion", [])),
        None if T is None else np.asarray(T, dtype=np.float64),
        str(d.get("source", "")),
    )


class RecordingWriter:
    """Writes frames and audio into a recording folder; ``close`` writes the audio file."""

    def __init__(self, folder: str | Path, intrinsics: CameraCalibration, fps: float = 15.0, color_ext: str = "png"):
        self.folder = Path(folder)
        (self.folder / "color").mkdir(parents=True, exist_ok=True)
        (self.folder / "depth").mkdir(exist_ok=True)
        self.color_ext = color_ext
        meta = {"format": FORMAT, "version": VERSION, "fps": fps, "camera": intrinsics_to_json(intrinsics)}
        (self.folder / "recording.json").write_text(json.dumps(meta, indent=2) + "\n")
        self._csv = open(self.folder / "frames.csv", "w", newline="")
        self._rows = csv.writer(self._csv)
        self._rows.writerow(["index", "t_s", "color", "depth"])
        self._audio: list[np.ndarray] = []
        self.frames = 0

    def add_frame(self, frame: RgbdFrame) -> None:
        import cv2

        name = f"{frame.index:06d}"
        color = f"color/{name}.{self.color_ext}"
        if not cv2.imwrite(str(self.folder / color), np.ascontiguousarray(frame.color[:, :, ::-1])):
            raise ConfigError(f"cannot write {self.folder / color}")
        depth = ""
        if frame.depth is not None:
            depth = f"depth/{name}.png"
            cv2.imwrite(str(self.folder / depth), frame.depth.astype(np.uint16))
        self._rows.writerow([frame.index, f"{frame.t_s:.6f}", color, depth])
        self.frames += 1

    def add_audio(self, block: AudioBlock) -> None:
        self._audio.append(resample(block.pcm, block.sample_rate, BUS_RATE))

    def close(self) -> None:
        from common.audio import write_wav

        self._csv.close()
        if self._audio:
            write_wav(self.folder / "audio.wav", np.concatenate(self._audio), BUS_RATE)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Recording:
    """A recording folder opened for reading (validated at construction)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        meta_path = self.folder / "recording.json"
        if not meta_path.is_file():
            raise ConfigError(f"{self.folder} is not an RGS recording (no recording.json)")
        try:
            meta = json.loads(meta_path.read_text())
            if meta.get("format") != FORMAT or int(meta.get("version", 0)) != VERSION:
                raise ConfigError(
                    f"{meta_path}: format {meta.get('format')!r} v{meta.get('version')} is not {FORMAT} v{VERSION}"
                )
            self.intrinsics = intrinsics_from_json(meta["camera"])
            self.fps = float(meta.get("fps", 15.0))
        except (ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"{meta_path}: invalid recording metadata ({type(exc).__name__}: {exc})") from None
        with open(self.folder / "frames.csv", newline="") as f:
            self.rows = [r for r in csv.DictReader(f)]
        self.intrinsics.source = self.intrinsics.source or f"replay:{self.folder.name}"

    def frame(self, i: int) -> RgbdFrame:
        import cv2

        row = self.rows[i]
        color = cv2.imread(str(self.folder / row["color"]), cv2.IMREAD_COLOR)
        if color is None:
            raise ConfigError(f"{self.folder / row['color']}: missing or unreadable image")
        depth = None
        if row.get("depth"):
            depth = cv2.imread(str(self.folder / row["depth"]), cv2.IMREAD_UNCHANGED)
            if depth is None or depth.dtype != np.uint16:
                raise ConfigError(f"{self.folder / row['depth']}: missing or not a 16-bit depth PNG")
        return RgbdFrame(int(row["index"]), float(row["t_s"]), color[:, :, ::-1].copy(), depth)

    def audio(self) -> np.ndarray | None:
        path = self.folder / "audio.wav"
        if not path.exists():
            return None
        pcm, rate = read_wav(path)
        return resample(pcm, rate, BUS_RATE)
