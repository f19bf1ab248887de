"""The motion model's inference path in numpy, and its export file ``inference.npz``.

The service runs only this path (float64 numpy: fast at batch 1), so it needs no torch: a
service restarted after a crash is back on the bus without torch's import (about 1–2 s on two
cores). ``save_checkpoint`` writes ``inference.npz`` beside ``model.pt`` with the sha256 of the
``model.pt`` it was made from; ``load_inference`` reads it when it matches (or when no
``model.pt`` is there, as on a board that runs only the service) and otherwise exports the
weights from ``model.pt`` through torch.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import ModelError
from common.geometry import aim_eyes, direction_angles, head_rotation
from common.robot import JOINTS, RobotModel

log = logging.getLogger(__name__)

CHECKPOINT_FILE = "model.pt"
INFERENCE_FILE = "inference.npz"
INFERENCE_FORMAT = "rgs-motion-inference"
INFERENCE_VERSION = 1
DEFAULT_DIR = Path(__file__).resolve().parent / "checkpoints" / "default"
REFINE_PASSES = 4  # head take-over passes when the eyes alone cannot reach
NETS = ("cond_encoder", "dec_fusion", "decoder", "prior")  # the networks inference runs
BUFFERS = ("eye_offset", "f_mean", "f_std", "y_mean", "y_std", "codebook")
Layer = tuple[np.ndarray, np.ndarray, bool]  # (weight (in, out), bias (out,), SiLU after it)


def limits_array(robot: RobotModel) -> np.ndarray:
    """(5, 2) [min, max] radians of eye_yaw, eye_pitch, head_yaw, head_pitch, head_roll."""
    return np.array([robot.limits_rad(j) for j in JOINTS], dtype=np.float64)


class NumpyMLP:
    """Linear layers with optional SiLU after each, evaluated in float64 numpy."""

    def __init__(self, layers: list[Layer]):
        self.layers = layers

    @classmethod
    def from_torch(cls, seq) -> NumpyMLP:  # noqa: ANN001 - a torch nn.Sequential of Linear/SiLU
        from torch import nn

        modules, layers = list(seq), []
        for i, m in enumerate(modules):
            if isinstance(m, nn.Linear):
                act = i + 1 < len(modules) and isinstance(modules[i + 1], nn.SiLU)
                layers.append((as_array(m.weight).T.copy(), as_array(m.bias), act))
        return cls(layers)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        for w, b, act in self.layers:
            x = x @ w + b
            if act:
                x = x / (1.0 + np.exp(-x))
        return x


def as_array(tensor) -> np.ndarray:  # noqa: ANN001 - a torch tensor
    """A float64 numpy copy of a torch tensor."""
    return tensor.detach().double().numpy().copy()


def numpy_features(
    eye: np.ndarray, head: np.ndarray, target: np.ndarray, eye_offset: np.ndarray, mean: np.ndarray, std: np.ndarray
) -> np.ndarray:
    """numpy twin of ``ConditionFeatures`` for one condition (float64)."""
    R = head_rotation(*head)
    local = R.T @ (target - R @ eye_offset)
    motor = np.array(direction_angles(local))
    raw = np.concatenate([eye, head, target, motor, motor - eye, [math.log(max(float(np.linalg.norm(local)), 1e-3))]])
    return (raw - mean) / std


class NumpyMotion:
    """The inference path of a MotionModel: features, prior and decoder (same numbers as the
    torch model, float64)."""

    def __init__(self, buffers: dict[str, np.ndarray], temperature: float, nets: dict[str, NumpyMLP]):
        self.eye_offset, self.codebook = buffers["eye_offset"], buffers["codebook"]
        self.f_mean, self.f_std = buffers["f_mean"], buffers["f_std"]
        self.y_mean, self.y_std = buffers["y_mean"], buffers["y_std"]
        self.temperature = temperature
        self.cond_encoder, self.dec_fusion = nets["cond_encoder"], nets["dec_fusion"]
        self.decoder, self.prior = nets["decoder"], nets["prior"]

    @classmethod
    def from_model(cls, model) -> NumpyMotion:  # noqa: ANN001 - a services.motion.model.MotionModel
        buffers = {
            "eye_offset": as_array(model.features.eye_offset),
            "f_mean": as_array(model.features.mean),
            "f_std": as_array(model.features.std),
            "y_mean": as_array(model.scaler.mean),
            "y_std": as_array(model.scaler.std),
            "codebook": as_array(model.vq.codebook),
        }
        sequences = {
            "cond_encoder": model.vq.cond_encoder,
            "dec_fusion": model.vq.dec_fusion,
            "decoder": model.vq.decoder,
            "prior": model.prior.net,
        }
        nets = {name: NumpyMLP.from_torch(seq) for name, seq in sequences.items()}
        return cls(buffers, float(model.prior.temperature), nets)

    @property
    def codes(self) -> int:
        return int(self.codebook.shape[0])

    def features(self, eye: np.ndarray, head: np.ndarray, target: np.ndarray) -> np.ndarray:
        return numpy_features(eye, head, target, self.eye_offset, self.f_mean, self.f_std)

    def probs(self, f: np.ndarray) -> np.ndarray:
        logits = self.prior(f) / self.temperature
        e = np.exp(logits - logits.max())
        return e / e.sum()

    def decode(self, f: np.ndarray, code: int) -> np.ndarray:
        """Δθ = [Δeye, Δhead] (rad) of one code."""
        h_c = self.cond_encoder(f)
        return self.decoder(self.dec_fusion(np.concatenate([self.codebook[code], h_c]))) * self.y_std + self.y_mean

    def decode_all(self, f: np.ndarray) -> np.ndarray:
        """(K, 5) Δθ (rad) of every code for one condition."""
        h_c = self.cond_encoder(f)
        fused = self.dec_fusion(np.concatenate([self.codebook, np.broadcast_to(h_c, (self.codes, h_c.size))], axis=1))
        return self.decoder(fused) * self.y_std + self.y_mean

    # ----------------------------------------------------------------- the export file
    def save(self, path: str | Path, source_sha256: str | None = None) -> Path:
        """Write the arrays to ``path`` (``inference.npz`` in a directory)."""
        path = Path(path)
        file = path / INFERENCE_FILE if path.is_dir() else path
        meta = {"format": INFERENCE_FORMAT, "version": INFERENCE_VERSION, "source_sha256": source_sha256}
        arrays: dict[str, Any] = {"meta": np.array(json.dumps(meta)), "temperature": np.array(self.temperature)}
        arrays |= {name: getattr(self, name) for name in BUFFERS}
        for name in NETS:
            for i, (w, b, act) in enumerate(getattr(self, name).layers):
                arrays |= {f"{name}.{i}.w": w, f"{name}.{i}.b": b, f"{name}.{i}.act": np.array(act)}
        np.savez_compressed(file, **arrays)
        return file

    @classmethod
    def load(cls, file: str | Path) -> tuple[NumpyMotion, dict[str, Any]]:
        """(the inference path, its meta) from an ``inference.npz``; ModelError names what is wrong."""
        file = Path(file)
        try:
            with np.load(file, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except Exception as exc:  # numpy raises several unrelated types for corrupt files
            raise ModelError(f"{file}: not a readable numpy archive ({type(exc).__name__}: {exc})") from None
        meta = _meta(arrays, file)
        missing = [k for k in (*BUFFERS, "temperature") if k not in arrays]
        if missing:
            raise ModelError(f"{file}: missing array(s) {', '.join(missing)}")
        nets = {name: NumpyMLP(_layers(arrays, name, file)) for name in NETS}
        buffers = {k: np.asarray(arrays[k], dtype=np.float64) for k in BUFFERS}
        bad = [k for k in arrays if k != "meta" and not np.all(np.isfinite(np.asarray(arrays[k], dtype=np.float64)))]
        if bad:
            raise ModelError(f"{file}: NaN or infinity in {', '.join(bad)}")
        motion = cls(buffers, float(arrays["temperature"]), nets)
        motion._check(file)
        return motion, meta

    def _check(self, file: Path) -> None:
        """Run one condition through every network: shapes that do not chain name the file."""
        try:
            probs = self.probs(np.zeros(len(self.f_mean)))
            ys = self.decode_all(np.zeros(len(self.f_mean)))
        except ValueError as exc:
            raise ModelError(f"{file}: the arrays' shapes do not chain into the networks: {exc}") from None
        if probs.shape != (self.codes,) or ys.shape != (self.codes, len(self.y_mean)) or self.eye_offset.shape != (3,):
            raise ModelError(
                f"{file}: prior gives {probs.shape[0]} probabilities for {self.codes} codes, decoder "
                f"{ys.shape[-1]} increments for {len(self.y_mean)}, eye offset has {self.eye_offset.size} values"
            )


def check_format(header: Any, file: Path, fmt: str, version: int, what: str, hint: str = "") -> dict[str, Any]:
    """``header`` (a checkpoint's payload or an export's meta) when it names ``fmt`` and
    ``version``; else ModelError saying what ``file`` is not (``what``: 'motion checkpoint' ...)."""
    if not isinstance(header, dict) or header.get("format") != fmt:
        found = header.get("format") if isinstance(header, dict) else None
        raise ModelError(f"{file}: not an RGS {what} (format {found!r})")
    if header.get("version") != version:
        raise ModelError(f"{file}: {what} version {header.get('version')} is not supported (expects {version}){hint}")
    return header


def _meta(arrays: dict[str, np.ndarray], file: Path) -> dict[str, Any]:
    try:
        meta = json.loads(str(arrays["meta"]))
    except (KeyError, ValueError):
        raise ModelError(f"{file}: no readable 'meta' entry: not an RGS motion inference file") from None
    return check_format(meta, file, INFERENCE_FORMAT, INFERENCE_VERSION, "motion inference file")


def _layers(arrays: dict[str, np.ndarray], name: str, file: Path) -> list[Layer]:
    layers, i = [], 0
    while f"{name}.{i}.w" in arrays:
        try:
            w, b = (np.asarray(arrays[f"{name}.{i}.{k}"], dtype=np.float64) for k in ("w", "b"))
            act = bool(arrays[f"{name}.{i}.act"])
        except KeyError as exc:
            raise ModelError(f"{file}: missing array {exc.args[0]}") from None
        if w.ndim != 2 or b.shape != (w.shape[1],):
            raise ModelError(f"{file}: {name}.{i}: weight {w.shape} and bias {b.shape} do not form a layer")
        layers.append((w, b, act))
        i += 1
    if not layers:
        raise ModelError(f"{file}: no layers of network {name!r}")
    return layers


def sha256(file: Path) -> str:
    return hashlib.sha256(file.read_bytes()).hexdigest()


def load_inference(path: str | Path | None = None) -> NumpyMotion:
    """The inference path of a checkpoint directory (or its ``model.pt``; None: the shipped one).

    ``inference.npz`` is used when it was made from the ``model.pt`` beside it (or stands alone);
    else the weights come from ``model.pt`` through torch. ModelError names what is wrong."""
    path = DEFAULT_DIR if path is None else Path(path)
    directory = path if path.is_dir() else path.parent
    pt, npz = directory / CHECKPOINT_FILE, directory / INFERENCE_FILE
    if npz.exists() and (path.is_dir() or path == npz):
        motion, meta = NumpyMotion.load(npz)
        if not pt.exists() or meta.get("source_sha256") == sha256(pt):
            return motion
        log.warning("%s was not made from %s (retrained?): loading the weights through torch", npz, pt)
    from services.motion.model import load_checkpoint

    return NumpyMotion.from_model(load_checkpoint(pt if path == npz else path).model)


def final_pose_np(
    eye: np.ndarray,
    head: np.ndarray,
    target: np.ndarray,
    y: np.ndarray,
    limits: np.ndarray,
    eye_offset: np.ndarray,
    refine: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """numpy twin of ``services.motion.pose.final_pose`` for one sample."""
    head_f = np.clip(head + y[2:], limits[2:, 0], limits[2:, 1])
    head_mask = np.abs(head_f - (head + y[2:])) > 1e-9
    eye_f = eye + y[:2]
    if refine:
        for _ in range(REFINE_PASSES):
            eye_f = np.array(aim_eyes(head_f, target, eye_offset))
            excess = eye_f - np.clip(eye_f, limits[:2, 0], limits[:2, 1])
            wanted = head_f + np.array([excess[0], excess[1], 0.0])
            head_f = np.clip(wanted, limits[2:, 0], limits[2:, 1])
            head_mask = np.abs(head_f - wanted) > 1e-9
        eye_f = np.array(aim_eyes(head_f, target, eye_offset))
    held = np.clip(eye_f, limits[:2, 0], limits[:2, 1])
    return held, head_f, np.concatenate([np.abs(held - eye_f) > 1e-9, head_mask])
