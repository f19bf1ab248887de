"""Two-stage training (paper §IV-B) plus the regression baseline on the same split.

Stage 1 trains the conditional VQ-VAE with L_vq = L_rec + ‖sg[z_e] − z_q‖² + β‖z_e − sg[z_q]‖²
(Eq. 2) and the geodesic L_rec (Eq. 5). The codebook starts from k-means on the encoder's
first outputs and dead codes (no sample in an epoch) are restarted on encodings of badly
reconstructed samples during the first part of training.

Stage 2 freezes the VQ-VAE and trains the prior with a focal loss on the encoder's codes z*
plus η·L_mc (Eq. 9) of the arg-max code through the frozen codebook and decoder; its gradient
is that of the expectation over all decoded codes (``mc_gradient="expected"``) or of a
straight-through one-hot (``"onehot"``). The prior reads its features with Gaussian noise (``prior_noise``) so that it does not
learn the training subjects' start poses. Each stage keeps the epoch with the lowest validation
eye + head MGD.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from common.errors import ConfigError
from services.motion.data import GazeShiftData, split_indices
from services.motion.evaluate import evaluate, mgd_deg, tensors
from services.motion.model import (
    ModelConfig,
    MotionModel,
    RegressionBaseline,
    RobotInfo,
    geodesic_loss,
    n_parameters,
    pose_distances,
)

log = logging.getLogger(__name__)
Tensor = torch.Tensor
Batch = dict[str, Tensor]


@dataclass(frozen=True)
class TrainConfig:
    """The paper's settings by default."""

    epochs: int = 200
    prior_epochs: int = 100
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    milestones: tuple[int, ...] = (100, 150)
    lr_decay: float = 0.5
    beta: float = 0.25
    lambda_rc: float = 1.0
    eta: float = 1.0
    lambda_mc: float = 1.0
    focal_gamma: float = 2.0
    mc_gradient: str = "expected"  # how the arg-max code passes gradients: see MC_GRADIENTS
    rec_in_degrees: bool = False  # L_rec of stage 1 in radians (Eq. 5 as written)
    mc_in_degrees: bool = True  # L_mc of stage 2 in degrees, the unit the paper reports MGD in
    calibrate_prior: bool = True  # fit the prior's temperature on the validation codes
    val_fraction: float = 0.2
    seed: int = 0
    threads: int = 1  # these networks are small: one thread is faster than two
    restart_fraction: float = 0.5  # restart dead codes during this first fraction of stage 1
    prior_noise: float = 0.5  # sd of Gaussian noise on the prior's (standardised) input features in stage 2
    baseline: bool = True


@dataclass
class Curves:
    """Validation MGD (deg) per epoch of each stage (the paper's Fig. 5) and of the baseline."""

    stage1: list[tuple[float, float]] = field(default_factory=list)
    stage2: list[tuple[float, float]] = field(default_factory=list)
    baseline: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class TrainResult:
    model: MotionModel
    baseline: RegressionBaseline | None
    metrics: dict[str, Any]
    curves: Curves


def angle_scale(in_degrees: bool) -> float:
    """Factor from radians to the unit of a geodesic loss term."""
    return 180.0 / math.pi if in_degrees else 1.0


def batches(n: int, size: int, generator: torch.Generator) -> Iterator[Tensor]:
    order = torch.randperm(n, generator=generator)
    for i in range(0, n, size):
        yield order[i : i + size]


@torch.no_grad()
def with_features(model: MotionModel, b: Batch) -> Batch:
    """Add the per-sample constant inputs: condition features f and motion features m."""
    return {
        **b,
        "f": model.features(b["eye"], b["head"], b["target"]),
        "m": model.motion_features(b["eye"], b["head"], b["target"], b["y"]),
    }


def take(b: Batch, index: Tensor) -> Batch:
    return {k: v[index] for k, v in b.items()}


def optimiser(params: Any, cfg: TrainConfig, scheduled: bool) -> tuple[torch.optim.Optimizer, Any]:
    opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay, foreach=True)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, list(cfg.milestones), cfg.lr_decay) if scheduled else None
    return opt, sched


def _progress(total: int, desc: str, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, disable=not enabled, leave=False, dynamic_ncols=True)


# --------------------------------------------------------------------------- stage 1


@torch.no_grad()
def kmeans_init(model: MotionModel, train: Batch, seed: int) -> None:
    """Initialise the codebook with k-means centres of the encoder's outputs."""
    from sklearn.cluster import KMeans

    z_e = model.vq.encode(model.vq.cond_encoder(train["f"]), train["m"]).numpy()
    km = KMeans(n_clusters=model.vq.codes, n_init=4, random_state=seed).fit(z_e)
    model.vq.codebook.copy_(torch.as_tensor(km.cluster_centers_, dtype=torch.float32))


@torch.no_grad()
def restart_dead_codes(model: MotionModel, train: Batch, counts: Tensor, generator: torch.Generator) -> int:
    """Move codes that took no sample onto encodings of the worst-reconstructed samples."""
    dead = (counts == 0).nonzero().flatten()
    if len(dead) == 0:
        return 0
    y_hat, z_e, _ = model.reconstruct(train["f"], train["m"])
    err = (y_hat - train["y"]).abs().sum(-1)
    worst = err.argsort(descending=True)[: max(len(dead) * 4, len(err) // 4)]
    pick = worst[torch.randperm(len(worst), generator=generator)[: len(dead)]]
    model.vq.codebook[dead] = z_e[pick] + 0.01 * torch.randn(len(dead), z_e.shape[1], generator=generator)
    return len(dead)


def vq_loss(model: MotionModel, b: Batch, cfg: TrainConfig) -> tuple[Tensor, Tensor]:
    """(L_vq, code indices) for one batch."""
    y_hat, z_e, q = model.reconstruct(b["f"], b["m"])
    rec = angle_scale(cfg.rec_in_degrees) * geodesic_loss(b["eye"], b["head"], y_hat, b["y"], cfg.lambda_rc)
    embed = ((z_e.detach() - q.z_q) ** 2).sum(-1).mean()
    commit = ((z_e - q.z_q.detach()) ** 2).sum(-1).mean()
    return rec + embed + cfg.beta * commit, q.index


@torch.no_grad()
def val_recon(model: MotionModel, val: Batch) -> tuple[float, float]:
    y_hat, _, _ = model.reconstruct(val["f"], val["m"])
    return mgd_deg(val["eye"], val["head"], y_hat, val["y"])


def train_stage1(
    model: MotionModel, train: Batch, val: Batch, cfg: TrainConfig, curves: Curves, progress: bool
) -> None:
    """Train the VQ-VAE; leave ``model`` at the best validation epoch."""
    g = torch.Generator().manual_seed(cfg.seed)
    kmeans_init(model, train, cfg.seed)
    params = [p for n, p in model.named_parameters() if not n.startswith("prior.")]
    opt, sched = optimiser(params, cfg, scheduled=True)
    best, best_state = math.inf, None
    bar = _progress(cfg.epochs, "stage 1 (VQ-VAE)", progress)
    for epoch in range(cfg.epochs):
        model.train()
        counts = torch.zeros(model.vq.codes, dtype=torch.long)
        for index in batches(len(train["y"]), cfg.batch_size, g):
            loss, codes = vq_loss(model, take(train, index), cfg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            counts += torch.bincount(codes, minlength=model.vq.codes)
        sched.step()
        if epoch < cfg.restart_fraction * cfg.epochs:
            restart_dead_codes(model, train, counts, g)
        model.eval()
        eye, head = val_recon(model, val)
        curves.stage1.append((eye, head))
        if eye + head < best:
            best, best_state = eye + head, copy.deepcopy(model.state_dict())
        bar.set_postfix(eye=f"{eye:.2f}", head=f"{head:.2f}", used=int((counts > 0).sum()))
        bar.update()
    bar.close()
    model.load_state_dict(best_state)


# --------------------------------------------------------------------------- stage 2


def focal_loss(logits: Tensor, target: Tensor, gamma: float) -> Tensor:
    """Mean of −(1 − p_t)^γ · log p_t (Lin et al. 2017)."""
    logp = torch.log_softmax(logits, dim=-1).gather(1, target.unsqueeze(1)).squeeze(1)
    return (-((1.0 - logp.exp()) ** gamma) * logp).mean()


def argmax_straight_through(logits: Tensor) -> Tensor:
    """One-hot of the arg-max code whose gradient is the softmax's: onehot + π − sg[π]."""
    probs = torch.softmax(logits, dim=-1)
    hard = nn.functional.one_hot(probs.argmax(-1), probs.shape[-1]).to(probs.dtype)
    return hard + probs - probs.detach()


def mc_onehot(model: MotionModel, h_c: Tensor, logits: Tensor, b: Batch, cfg: TrainConfig) -> Tensor:
    """L_mc of the arg-max code; gradient through the straight-through one-hot (onehot + π − sg[π])."""
    z_q = argmax_straight_through(logits) @ model.vq.codebook
    y_hat = model.scaler.restore(model.vq.decode(z_q, h_c))
    return angle_scale(cfg.mc_in_degrees) * geodesic_loss(b["eye"], b["head"], y_hat, b["y"], cfg.lambda_mc)


def mc_expected(model: MotionModel, h_c: Tensor, logits: Tensor, b: Batch, cfg: TrainConfig) -> Tensor:
    """L_mc of the arg-max code; gradient of its expectation under π over all K decoded codes.

    Forward value: L_mc(ẑ). Backward: ∂/∂π of Σ_k π_k·L_mc(k), exact because all K codes are
    decoded — it tells the prior which codes' motions are closer, not only whether ẑ is.
    """
    k = model.vq.codes
    y_all = model.scaler.restore(
        model.vq.decode(model.vq.codebook.expand(len(h_c), -1, -1), h_c.unsqueeze(1).expand(-1, k, -1))
    )
    rep = lambda x: x.unsqueeze(1).expand(-1, k, -1)  # noqa: E731
    d_eye, d_head = pose_distances(rep(b["eye"]), rep(b["head"]), y_all, rep(b["y"]))
    per_code = angle_scale(cfg.mc_in_degrees) * (d_eye + cfg.lambda_mc * d_head)  # (B, K)
    probs = torch.softmax(logits, dim=-1)
    chosen = per_code.gather(1, probs.argmax(-1, keepdim=True)).squeeze(1)
    expected = (probs * per_code).sum(-1)
    return (chosen + expected - expected.detach()).mean()


MC_GRADIENTS = {"expected": mc_expected, "onehot": mc_onehot}


def prior_loss(model: MotionModel, b: Batch, cfg: TrainConfig, generator: torch.Generator | None = None) -> Tensor:
    """L_prior = L_focal(π, z*) + η·L_mc(ẑ, c) through the frozen decoder (Eqs. 8–9).

    With ``cfg.prior_noise`` the prior reads its features with Gaussian noise of that sd (in units of
    the training sd); the decoder still reads the exact features.
    """
    f = b["f"]
    if cfg.prior_noise > 0.0:
        f = f + cfg.prior_noise * torch.randn(f.shape, generator=generator)
    logits = model.prior(f)
    mc = MC_GRADIENTS[cfg.mc_gradient](model, model.vq.cond_encoder(b["f"]), logits, b, cfg)
    return focal_loss(logits, b["code"], cfg.focal_gamma) + cfg.eta * mc


@torch.no_grad()
def val_prior(model: MotionModel, val: Batch) -> tuple[float, float]:
    y_hat = model.decode_codes(val["f"], model.logits(val["f"]).argmax(-1))
    return mgd_deg(val["eye"], val["head"], y_hat, val["y"])


def train_stage2(
    model: MotionModel, train: Batch, val: Batch, cfg: TrainConfig, curves: Curves, progress: bool
) -> None:
    """Freeze the VQ-VAE, label z* with its encoder, train the prior; keep the best epoch."""
    for name, p in model.named_parameters():
        p.requires_grad_(name.startswith("prior."))
    with torch.no_grad():
        train = {**train, "code": model.encode_codes(train["f"], train["m"])}
    g = torch.Generator().manual_seed(cfg.seed + 1)
    opt, _ = optimiser(model.prior.parameters(), cfg, scheduled=False)
    best, best_state = math.inf, None
    bar = _progress(cfg.prior_epochs, "stage 2 (prior)", progress)
    for _ in range(cfg.prior_epochs):
        model.train()
        for index in batches(len(train["y"]), cfg.batch_size, g):
            loss = prior_loss(model, take(train, index), cfg, g)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        model.eval()
        eye, head = val_prior(model, val)
        curves.stage2.append((eye, head))
        if eye + head < best:
            best, best_state = eye + head, copy.deepcopy(model.prior.state_dict())
        bar.set_postfix(eye=f"{eye:.2f}", head=f"{head:.2f}")
        bar.update()
    bar.close()
    model.prior.load_state_dict(best_state)
    if cfg.calibrate_prior:
        with torch.no_grad():
            fit_temperature(model, val["f"], model.encode_codes(val["f"], val["m"]))
    for p in model.parameters():
        p.requires_grad_(True)


@torch.no_grad()
def fit_temperature(model: MotionModel, f: Tensor, codes: Tensor) -> float:
    """Temperature scaling (Guo et al. 2017): the τ in [e^-2, e^3] minimising the NLL of ``codes``."""
    model.prior.temperature.fill_(1.0)
    logits = model.prior(f)
    taus = torch.exp(torch.linspace(-2.0, 3.0, 201))
    nll = torch.stack([nn.functional.cross_entropy(logits / t, codes) for t in taus])
    tau = float(taus[int(nll.argmin())])
    model.prior.temperature.fill_(tau)
    return tau


# --------------------------------------------------------------------------- baseline


def train_baseline(
    baseline: RegressionBaseline, train: Batch, val: Batch, cfg: TrainConfig, curves: Curves, progress: bool
) -> None:
    """The regression MLP with the same loss, optimiser, schedule, epochs and split as stage 1."""
    baseline.fit_scalers(train["eye"], train["head"], train["target"], train["y"])
    with torch.no_grad():
        train = {**train, "f": baseline.features(train["eye"], train["head"], train["target"])}
        val = {**val, "f": baseline.features(val["eye"], val["head"], val["target"])}
    g = torch.Generator().manual_seed(cfg.seed + 2)
    opt, sched = optimiser(baseline.parameters(), cfg, scheduled=True)
    best, best_state = math.inf, None
    bar = _progress(cfg.epochs, "baseline (regression)", progress)
    for _ in range(cfg.epochs):
        baseline.train()
        for index in batches(len(train["y"]), cfg.batch_size, g):
            b = take(train, index)
            loss = angle_scale(cfg.rec_in_degrees) * geodesic_loss(
                b["eye"], b["head"], baseline(b["f"]), b["y"], cfg.lambda_rc
            )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        sched.step()
        baseline.eval()
        with torch.no_grad():
            eye, head = mgd_deg(val["eye"], val["head"], baseline(val["f"]), val["y"])
        curves.baseline.append((eye, head))
        if eye + head < best:
            best, best_state = eye + head, copy.deepcopy(baseline.state_dict())
        bar.update()
    bar.close()
    baseline.load_state_dict(best_state)


# --------------------------------------------------------------------------- all


def timed(fn: Callable[[], None]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def check_trainable(rows: int, cfg: TrainConfig, model_cfg: ModelConfig) -> None:
    """ConfigError unless ``rows`` gaze shifts and ``cfg`` can train: every code needs a training
    sample to start from (k-means), validation at least one, each stage at least one epoch."""
    for name, value in (("epochs", cfg.epochs), ("prior_epochs", cfg.prior_epochs), ("threads", cfg.threads)):
        if value < 1:
            raise ConfigError(f"{name} must be at least 1, got {value}")
    if not 0.0 < cfg.val_fraction < 1.0:
        raise ConfigError(f"val_fraction must lie between 0 and 1, got {cfg.val_fraction}")
    n_train = rows - max(1, int(round(rows * cfg.val_fraction)))
    if n_train < model_cfg.codes:
        need = next(
            n
            for n in range(model_cfg.codes + 1, 100 * model_cfg.codes)
            if n - max(1, round(n * cfg.val_fraction)) >= model_cfg.codes
        )
        raise ConfigError(
            f"training needs at least {need} gaze shifts ({model_cfg.codes} codes, each started from a training "
            f"sample, and a {cfg.val_fraction:.0%} validation split); the data has {rows}"
        )


def train_all(
    data: GazeShiftData,
    robot: RobotInfo,
    limits: Tensor,
    cfg: TrainConfig | None = None,
    model_cfg: ModelConfig | None = None,
    progress: bool = True,
) -> TrainResult:
    """Both stages and the baseline on one 8:2 split; metrics on the validation part."""
    cfg, model_cfg = cfg or TrainConfig(), model_cfg or ModelConfig()
    if cfg.mc_gradient not in MC_GRADIENTS:
        raise ConfigError(f"mc_gradient {cfg.mc_gradient!r} is unknown; known: {sorted(MC_GRADIENTS)}")
    check_trainable(len(data), cfg, model_cfg)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    train_idx, val_idx = split_indices(len(data), cfg.val_fraction, cfg.seed)
    train, val = tensors(data.subset(train_idx)), tensors(data.subset(val_idx))
    model = MotionModel(model_cfg, robot.eye_offset_m)
    model.fit_scalers(train["eye"], train["head"], train["target"], train["y"])
    train, val = with_features(model, train), with_features(model, val)
    curves = Curves()
    t1 = timed(lambda: train_stage1(model, train, val, cfg, curves, progress))
    t2 = timed(lambda: train_stage2(model, train, val, cfg, curves, progress))
    baseline, t_base = None, 0.0
    if cfg.baseline:
        torch.manual_seed(cfg.seed)
        baseline = RegressionBaseline(model_cfg, robot.eye_offset_m)
        t_base = timed(lambda: train_baseline(baseline, train, val, cfg, curves, progress))
    model.eval()
    metrics = evaluate(model, baseline, data.subset(val_idx), limits, seed=cfg.seed)
    train_codes = model.encode_codes(train["f"], train["m"]).detach()
    metrics.update(
        {
            "train_codes_used": int(
                (torch.bincount(train_codes, minlength=model.vq.codes) >= 0.01 * len(train_codes)).sum()
            ),
            "train_seconds": t1 + t2,
            "stage1_seconds": t1,
            "stage2_seconds": t2,
            "baseline_seconds": t_base,
            "train_samples": len(train_idx),
            "val_samples": len(val_idx),
            "threads": cfg.threads,
            "parameters_vqvae": n_parameters(model.vq),
            "parameters_prior": n_parameters(model.prior),
            "parameters_baseline": n_parameters(baseline) if baseline is not None else 0,
            "best_epoch_stage1": int(np.argmin([a + b for a, b in curves.stage1])) + 1,
            "best_epoch_stage2": int(np.argmin([a + b for a, b in curves.stage2])) + 1,
            "prior_temperature": float(model.prior.temperature),
            "train_config": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()},
            "model_config": asdict(model_cfg),
        }
    )
    return TrainResult(model, baseline, metrics, curves)
