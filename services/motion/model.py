"""The conditional VQ-VAE (paper §III-C), its conditional prior, the regression baseline and
the checkpoint format.

Condition c = {θ^e (2), θ^h (3), x^{g,3d} (3)}; motion y = {Δθ^e (2), Δθ^h (3)}, radians and
metres in the base frame. The condition features add fixed geometry to the raw c — the
target's direction from the eye centre in the current head frame (the head motor error), the
eye's motor error and the log distance — then standardise with training statistics. Every
model here (VQ-VAE, prior, regression baseline) reads the same features.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from common.errors import ModelError
from services.motion import rotations as rot
from services.motion.inference import CHECKPOINT_FILE, DEFAULT_DIR, NumpyMotion, check_format, sha256
from services.motion.synthetic import DEFAULT_CODES

log = logging.getLogger(__name__)
Tensor = torch.Tensor

FORMAT = "rgs-motion"
VERSION = 1
N_FEATURES = 13
N_MOTION = 5
N_MOTION_IN = 5


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the networks."""

    hidden: int = 64
    latent: int = 8
    codes: int = DEFAULT_CODES
    prior_hidden: int = 64
    baseline_hidden: int = 96
    baseline_layers: int = 3


def mlp(sizes: list[int], final_activation: bool = False) -> nn.Sequential:
    """Linear layers with SiLU between them (and after the last one if ``final_activation``)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or final_activation:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


class ConditionFeatures(nn.Module):
    """c → standardised features (B, 13); no trainable parameters."""

    def __init__(self, eye_offset_m: tuple[float, float, float] = (0.08, 0.0, 0.10)):
        super().__init__()
        self.register_buffer("eye_offset", torch.tensor(eye_offset_m, dtype=torch.float32))
        self.register_buffer("mean", torch.zeros(N_FEATURES))
        self.register_buffer("std", torch.ones(N_FEATURES))

    def raw(self, eye: Tensor, head: Tensor, target: Tensor) -> Tensor:
        local = rot.target_in_head(head, target, self.eye_offset)
        motor = rot.direction_angles(local)
        distance = torch.linalg.norm(local, dim=-1, keepdim=True).clamp_min(1e-3)
        return torch.cat([eye, head, target, motor, motor - eye, torch.log(distance)], dim=-1)

    def fit(self, eye: Tensor, head: Tensor, target: Tensor) -> None:
        """Set the standardisation from training data."""
        f = self.raw(eye, head, target)
        self.mean.copy_(f.mean(0))
        self.std.copy_(f.std(0).clamp_min(1e-3))

    def forward(self, eye: Tensor, head: Tensor, target: Tensor) -> Tensor:
        return (self.raw(eye, head, target) - self.mean) / self.std


class MotionScaler(nn.Module):
    """Standardises y = [Δeye, Δhead] (radians) for the networks."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(N_MOTION))
        self.register_buffer("std", torch.ones(N_MOTION))

    def fit(self, y: Tensor) -> None:
        self.mean.copy_(y.mean(0))
        self.std.copy_(y.std(0).clamp_min(1e-3))

    def normalise(self, y: Tensor) -> Tensor:
        return (y - self.mean) / self.std

    def restore(self, y_n: Tensor) -> Tensor:
        return y_n * self.std + self.mean


class MotionFeatures(nn.Module):
    """What the reconstruction encoder reads: y described relative to c (B, 5), standardised.

    The descriptors do not change sign with the direction of the shift (the condition already
    says where the target is), so the codes capture *how* a person moved: per axis the head's
    share of the head motor error T in the soft form h·T / (T² + ε²) (→ 0 for small shifts,
    where styles do not differ), the final eye eccentricity along T, e·T / √(T² + ε²), and the
    final head roll. Together with c they determine y (except h when T ≈ 0).
    """

    SOFT_RAD = math.radians(10.0)

    def __init__(self, eye_offset_m: tuple[float, float, float] = (0.08, 0.0, 0.10)):
        super().__init__()
        self.register_buffer("eye_offset", torch.tensor(eye_offset_m, dtype=torch.float32))
        self.register_buffer("mean", torch.zeros(N_MOTION_IN))
        self.register_buffer("std", torch.ones(N_MOTION_IN))

    def raw(self, eye: Tensor, head: Tensor, target: Tensor, y: Tensor) -> Tensor:
        motor = rot.direction_angles(rot.target_in_head(head, target, self.eye_offset))
        eps2 = self.SOFT_RAD**2
        share = y[..., 2:4] * motor / (motor * motor + eps2)
        eye_along = (eye + y[..., :2]) * motor / torch.sqrt(motor * motor + eps2)
        return torch.cat([share, eye_along, head[..., 2:3] + y[..., 4:5]], dim=-1)

    def fit(self, eye: Tensor, head: Tensor, target: Tensor, y: Tensor) -> None:
        m = self.raw(eye, head, target, y)
        self.mean.copy_(m.mean(0))
        self.std.copy_(m.std(0).clamp_min(1e-3))

    def forward(self, eye: Tensor, head: Tensor, target: Tensor, y: Tensor) -> Tensor:
        return (self.raw(eye, head, target, y) - self.mean) / self.std


@dataclass
class Quantized:
    """Result of the nearest-neighbour lookup: straight-through z_q, the raw code vectors, indices."""

    z_q_st: Tensor
    z_q: Tensor
    index: Tensor


class VQVAE(nn.Module):
    """Recon encoder + condition encoder → encoder fusion → z_e → codebook → decoder fusion → decoder."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        h, d = cfg.hidden, cfg.latent
        self.cond_encoder = mlp([N_FEATURES, h, h], final_activation=True)
        self.recon_encoder = mlp([N_MOTION_IN, h, h], final_activation=True)
        self.enc_fusion = mlp([2 * h, h, d])
        self.codebook = nn.Parameter(torch.randn(cfg.codes, d) * 0.1)
        self.dec_fusion = mlp([d + h, h, h], final_activation=True)
        self.decoder = mlp([h, h, N_MOTION])

    @property
    def codes(self) -> int:
        return int(self.codebook.shape[0])

    def encode(self, h_c: Tensor, m: Tensor) -> Tensor:
        """z_e from condition features h_c and the motion features m."""
        return self.enc_fusion(torch.cat([self.recon_encoder(m), h_c], dim=-1))

    def quantize(self, z_e: Tensor) -> Quantized:
        """Nearest codebook entry (squared L2); gradients pass straight through to z_e."""
        index = torch.cdist(z_e, self.codebook).argmin(dim=-1)
        z_q = self.codebook[index]
        return Quantized(z_e + (z_q - z_e).detach(), z_q, index)

    def decode(self, z_q: Tensor, h_c: Tensor) -> Tensor:
        """Normalised ŷ from a code vector and condition features."""
        return self.decoder(self.dec_fusion(torch.cat([z_q, h_c], dim=-1)))


class Prior(nn.Module):
    """g_φ(c) = net(c) / τ: logits over the K codes; p(z|c) = softmax(g_φ(c)).

    τ (``temperature``) is fitted after training on held-out codes (temperature scaling); it
    leaves the arg-max unchanged and calibrates the sampling probabilities.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.net = mlp([N_FEATURES, cfg.prior_hidden, cfg.prior_hidden, cfg.codes])
        self.register_buffer("temperature", torch.ones(()))

    def forward(self, f: Tensor) -> Tensor:
        return self.net(f) / self.temperature


class MotionModel(nn.Module):
    """The trained system: features, VQ-VAE and prior.

    Methods take the condition features ``f = model.features(eye, head, target)`` (B, 13) and,
    for the encoder, the motion features ``m = model.motion_features(eye, head, target, y)``;
    both are constant per sample, so training computes them once.
    """

    def __init__(self, cfg: ModelConfig, eye_offset_m: tuple[float, float, float]):
        super().__init__()
        self.cfg = cfg
        self.features = ConditionFeatures(eye_offset_m)
        self.motion_features = MotionFeatures(eye_offset_m)
        self.scaler = MotionScaler()
        self.vq = VQVAE(cfg)
        self.prior = Prior(cfg)

    def fit_scalers(self, eye: Tensor, head: Tensor, target: Tensor, y: Tensor) -> None:
        """Set every standardisation from training data."""
        self.features.fit(eye, head, target)
        self.motion_features.fit(eye, head, target, y)
        self.scaler.fit(y)

    def reconstruct(self, f: Tensor, m: Tensor) -> tuple[Tensor, Tensor, Quantized]:
        """(ŷ in radians, z_e, quantized) through encoder, codebook and decoder (training path)."""
        h_c = self.vq.cond_encoder(f)
        z_e = self.vq.encode(h_c, m)
        q = self.vq.quantize(z_e)
        return self.scaler.restore(self.vq.decode(q.z_q_st, h_c)), z_e, q

    def encode_codes(self, f: Tensor, m: Tensor) -> Tensor:
        """z* — the code the encoder selects for each (c, y)."""
        return self.vq.quantize(self.vq.encode(self.vq.cond_encoder(f), m)).index

    def logits(self, f: Tensor) -> Tensor:
        return self.prior(f)

    def decode_codes(self, f: Tensor, codes: Tensor) -> Tensor:
        """ŷ (radians) for integer codes (B,) — or (B, S) for S codes per condition."""
        h_c = self.vq.cond_encoder(f)
        if codes.dim() == 2:
            h_c = h_c.unsqueeze(1).expand(-1, codes.shape[1], -1)
        return self.scaler.restore(self.vq.decode(self.vq.codebook[codes], h_c))

    def decode_all(self, f: Tensor) -> Tensor:
        """(B, K, 5) ŷ of every code for each condition."""
        return self.decode_codes(f, torch.arange(self.vq.codes).expand(f.shape[0], -1))


class RegressionBaseline(nn.Module):
    """The deterministic reference: a plain MLP from the same condition features to y."""

    def __init__(self, cfg: ModelConfig, eye_offset_m: tuple[float, float, float]):
        super().__init__()
        self.features = ConditionFeatures(eye_offset_m)
        self.scaler = MotionScaler()
        self.net = mlp([N_FEATURES] + [cfg.baseline_hidden] * cfg.baseline_layers + [N_MOTION])

    def fit_scalers(self, eye: Tensor, head: Tensor, target: Tensor, y: Tensor) -> None:
        self.features.fit(eye, head, target)
        self.scaler.fit(y)

    def forward(self, f: Tensor) -> Tensor:
        """ŷ (radians) from condition features ``f = self.features(eye, head, target)``."""
        return self.scaler.restore(self.net(f))


def n_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def split_motion(y: Tensor) -> tuple[Tensor, Tensor]:
    """y (..., 5) → (Δeye (..., 2), Δhead (..., 3))."""
    return y[..., :2], y[..., 2:]


def pose_mgd(eye: Tensor, head: Tensor, y_hat: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
    """Per-sample geodesic distances (rad) of the final eye and head poses (paper Eqs. 3–5)."""
    de_hat, dh_hat = split_motion(y_hat)
    de, dh = split_motion(y)
    d_eye = rot.geodesic_distance(rot.eye_rotation(eye + de_hat), rot.eye_rotation(eye + de))
    d_head = rot.geodesic_distance(rot.head_rotation(head + dh_hat), rot.head_rotation(head + dh))
    return d_eye, d_head


def pose_distances(eye: Tensor, head: Tensor, y_hat: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
    """The same distances as ``pose_mgd`` through quaternions: fewer operations, for training losses."""
    de_hat, dh_hat = split_motion(y_hat)
    de, dh = split_motion(y)
    d_eye = rot.quaternion_distance(rot.eye_quaternion(eye + de_hat), rot.eye_quaternion(eye + de))
    d_head = rot.quaternion_distance(rot.head_quaternion(head + dh_hat), rot.head_quaternion(head + dh))
    return d_eye, d_head


def geodesic_loss(eye: Tensor, head: Tensor, y_hat: Tensor, y: Tensor, weight_head: float = 1.0) -> Tensor:
    """L_rec / L_mc (Eqs. 5, 9): mean over the batch of d_g(eye) + λ·d_g(head), radians."""
    d_eye, d_head = pose_distances(eye, head, y_hat, y)
    return (d_eye + weight_head * d_head).mean()


# --------------------------------------------------------------------------- checkpoints


@dataclass(frozen=True)
class RobotInfo:
    """The robot a checkpoint was trained for (what its geometry and data assumed)."""

    name: str
    eye_offset_m: tuple[float, float, float]


@dataclass
class Checkpoint:
    model: MotionModel
    baseline: RegressionBaseline | None
    robot: RobotInfo
    meta: dict[str, Any]


def save_checkpoint(
    path_dir: str | Path,
    model: MotionModel,
    baseline: RegressionBaseline | None,
    robot: RobotInfo,
    meta: dict[str, Any] | None = None,
) -> Path:
    """Write ``model.pt`` (tensors and plain values only, loadable with weights_only) and its
    numpy export ``inference.npz`` (what the service runs, without torch)."""
    out = Path(path_dir)
    out.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": asdict(model.cfg),
        "robot": {"name": robot.name, "eye_offset_m": list(robot.eye_offset_m)},
        "model": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "baseline": None if baseline is None else {k: v.detach().clone() for k, v in baseline.state_dict().items()},
        "meta": meta or {},
    }
    torch.save(payload, out / CHECKPOINT_FILE)
    NumpyMotion.from_model(model).save(out, source_sha256=sha256(out / CHECKPOINT_FILE))
    return out / CHECKPOINT_FILE


def _read_payload(path: Path) -> dict[str, Any]:
    file = path / CHECKPOINT_FILE if path.is_dir() else path
    if not file.exists():
        raise ModelError(f"no motion checkpoint at {file}")
    try:
        payload = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several unrelated types for corrupt files
        raise ModelError(f"{file}: not a readable torch checkpoint ({type(exc).__name__}: {exc})") from None
    return check_format(payload, file, FORMAT, VERSION, "motion checkpoint", "; retrain with `rgs train motion`")


def _load_state(module: nn.Module, state: dict[str, Tensor], what: str, file: Path) -> None:
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()
        raise ModelError(f"{file}: {what} weights do not match the model's shapes: {' '.join(first[:3])}") from None


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Load a checkpoint directory (or its model.pt); checks format, version and every shape."""
    path = Path(path)
    payload = _read_payload(path)
    try:
        cfg = ModelConfig(**payload["config"])
        robot = RobotInfo(str(payload["robot"]["name"]), tuple(float(v) for v in payload["robot"]["eye_offset_m"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{path}: checkpoint config is invalid: {exc}") from None
    model = MotionModel(cfg, robot.eye_offset_m)
    _load_state(model, payload["model"], "motion model", path)
    baseline = None
    if payload.get("baseline") is not None:
        baseline = RegressionBaseline(cfg, robot.eye_offset_m)
        _load_state(baseline, payload["baseline"], "regression baseline", path)
    model.eval()
    if baseline is not None:
        baseline.eval()
    return Checkpoint(model, baseline, robot, dict(payload.get("meta") or {}))


def load_default() -> Checkpoint:
    """The shipped checkpoint (services/motion/checkpoints/default)."""
    return load_checkpoint(DEFAULT_DIR)


def degrees(x: Tensor | float) -> float:
    return float(x) * 180.0 / math.pi
