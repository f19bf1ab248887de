"""VQ-VAE invariants, the prior's losses, checkpoints and the numpy inference twin."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from common.errors import ModelError
from common.robot import load_robot
from services.motion.evaluate import tensors
from services.motion.inference import NumpyMotion, final_pose_np
from services.motion.model import (
    CHECKPOINT_FILE,
    ModelConfig,
    MotionModel,
    RegressionBaseline,
    RobotInfo,
    geodesic_loss,
    load_checkpoint,
    pose_mgd,
    save_checkpoint,
)
from services.motion.pose import final_pose, limits_tensor
from services.motion.synthetic import generate
from services.motion.train import (
    TrainConfig,
    argmax_straight_through,
    fit_temperature,
    focal_loss,
    mc_expected,
    mc_onehot,
    prior_loss,
    vq_loss,
    with_features,
)

OFFSET = (0.08, 0.0, 0.10)


@pytest.fixture(scope="module")
def robot():
    return load_robot("head")


@pytest.fixture(scope="module")
def batch(robot):
    torch.manual_seed(0)
    data = generate(robot, 64, seed=3)
    model = MotionModel(ModelConfig(), OFFSET)
    b = tensors(data)
    model.fit_scalers(b["eye"], b["head"], b["target"], b["y"])
    return model, with_features(model, b)


def test_quantize_returns_the_nearest_codebook_entry(batch):
    model, b = batch
    with torch.no_grad():
        z_e = model.vq.encode(model.vq.cond_encoder(b["f"]), b["m"])
        q = model.vq.quantize(z_e)
    brute = ((z_e[:, None, :] - model.vq.codebook[None]) ** 2).sum(-1).argmin(-1)
    assert torch.equal(q.index, brute)
    assert torch.allclose(q.z_q, model.vq.codebook[q.index])
    assert torch.allclose(q.z_q_st, q.z_q, atol=1e-6)  # forward value is the code vector


def test_straight_through_passes_gradients_to_the_encoder(batch):
    model, b = batch
    model.zero_grad()
    loss, _ = vq_loss(model, b, TrainConfig())
    loss.backward()
    assert model.vq.recon_encoder[0].weight.grad.abs().sum() > 0
    assert model.vq.codebook.grad.abs().sum() > 0  # the embedding term moves the codebook


def test_one_batch_can_be_overfit(robot):
    torch.manual_seed(1)
    model = MotionModel(ModelConfig(), OFFSET)
    b = tensors(generate(robot, 32, seed=5))
    model.fit_scalers(b["eye"], b["head"], b["target"], b["y"])
    b = with_features(model, b)
    opt = torch.optim.Adam([p for n, p in model.named_parameters() if not n.startswith("prior.")], lr=3e-3)
    cfg = TrainConfig()
    first = float(vq_loss(model, b, cfg)[0].detach())
    for _ in range(300):
        loss, _ = vq_loss(model, b, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
    y_hat, _, _ = model.reconstruct(b["f"], b["m"])
    d_eye, d_head = pose_mgd(b["eye"], b["head"], y_hat.detach(), b["y"])
    assert float(loss.detach()) < 0.1 * first
    assert float(torch.rad2deg(d_eye).mean()) < 2.0 and float(torch.rad2deg(d_head).mean()) < 2.0


def test_geodesic_loss_is_zero_for_the_truth_and_grows_with_error(batch):
    _, b = batch
    assert float(geodesic_loss(b["eye"], b["head"], b["y"], b["y"])) < 1e-4
    off = b["y"] + torch.tensor([0.1, 0.0, 0.0, 0.0, 0.0])
    assert float(geodesic_loss(b["eye"], b["head"], off, b["y"])) == pytest.approx(0.1, abs=2e-3)


def test_focal_loss_with_gamma_zero_is_cross_entropy():
    logits, target = torch.randn(16, 10), torch.randint(0, 10, (16,))
    assert float(focal_loss(logits, target, 0.0)) == pytest.approx(
        float(torch.nn.functional.cross_entropy(logits, target)), rel=1e-6
    )
    assert float(focal_loss(logits, target, 2.0)) < float(focal_loss(logits, target, 0.0))


def test_argmax_estimators_have_the_argmax_value_and_a_gradient(batch):
    model, b = batch
    logits = torch.randn(len(b["y"]), model.vq.codes, requires_grad=True)
    st = argmax_straight_through(logits)
    assert torch.equal(st.detach().argmax(-1), logits.argmax(-1)) and torch.allclose(
        st.detach().sum(-1), torch.ones(len(st))
    )
    h_c = model.vq.cond_encoder(b["f"]).detach()
    cfg = TrainConfig(mc_in_degrees=False)
    onehot, expected = mc_onehot(model, h_c, logits, b, cfg), mc_expected(model, h_c, logits, b, cfg)
    assert float(onehot.detach()) == pytest.approx(
        float(expected.detach()), rel=1e-5
    )  # same forward value: L_mc of the arg-max
    for loss in (onehot, expected):
        (grad,) = torch.autograd.grad(loss, logits)
        assert grad.abs().sum() > 0


def test_prior_input_noise_reaches_the_prior_only(batch, monkeypatch):
    """Stage 2 regularises the prior with noise on its input features; the frozen decoder reads them exact."""
    model, b = batch
    b = {**b, "code": torch.randint(0, model.vq.codes, (len(b["y"]),), generator=torch.Generator().manual_seed(1))}
    seen: dict[str, torch.Tensor] = {}
    prior_forward, cond_forward = model.prior.forward, model.vq.cond_encoder.forward
    monkeypatch.setattr(model.prior, "forward", lambda f: (seen.__setitem__("prior", f), prior_forward(f))[1])
    monkeypatch.setattr(model.vq.cond_encoder, "forward", lambda f: (seen.__setitem__("cond", f), cond_forward(f))[1])
    exact = float(prior_loss(model, b, TrainConfig(prior_noise=0.0), torch.Generator().manual_seed(2)).detach())
    assert torch.equal(seen["prior"], b["f"]) and torch.equal(seen["cond"], b["f"])
    noisy = [
        float(prior_loss(model, b, TrainConfig(prior_noise=0.5), torch.Generator().manual_seed(s)).detach())
        for s in (2, 2, 3)
    ]
    assert torch.equal(seen["cond"], b["f"])
    sd = float((seen["prior"] - b["f"]).std())
    assert 0.45 < sd < 0.55
    assert noisy[0] == noisy[1] != noisy[2] and noisy[0] != exact
    assert TrainConfig().prior_noise > 0.0  # on by default


def test_temperature_calibration_keeps_the_argmax(batch):
    model, b = batch
    codes = torch.randint(0, model.vq.codes, (len(b["y"]),))
    before = model.logits(b["f"]).argmax(-1)
    tau = fit_temperature(model, b["f"], codes)
    assert tau > 0 and torch.equal(model.logits(b["f"]).argmax(-1), before)
    model.prior.temperature.fill_(1.0)


def test_checkpoint_round_trip(tmp_path, batch):
    model, b = batch
    baseline = RegressionBaseline(ModelConfig(), OFFSET)
    save_checkpoint(tmp_path, model, baseline, RobotInfo("head", OFFSET), {"command": "x"})
    ck = load_checkpoint(tmp_path)
    with torch.no_grad():
        codes = torch.arange(len(b["y"])) % model.vq.codes
        assert torch.equal(ck.model.decode_codes(b["f"], codes), model.decode_codes(b["f"], codes))
        assert torch.equal(ck.baseline(b["f"]), baseline(b["f"]))
    assert ck.robot.name == "head" and ck.meta["command"] == "x"


def test_checkpoint_errors_are_clear(tmp_path, batch):
    model, _ = batch
    with pytest.raises(ModelError, match="no motion checkpoint"):
        load_checkpoint(tmp_path / "nothing")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / CHECKPOINT_FILE).write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match="not a readable torch checkpoint"):
        load_checkpoint(tmp_path / "junk")
    path = save_checkpoint(tmp_path / "v", model, None, RobotInfo("head", OFFSET))
    payload = torch.load(path, weights_only=True)
    torch.save({**payload, "version": 99}, path)
    with pytest.raises(ModelError, match="version 99 is not supported"):
        load_checkpoint(path)
    torch.save({**payload, "config": {**payload["config"], "codes": 12}}, path)
    with pytest.raises(ModelError, match="do not match the model's shapes"):
        load_checkpoint(path)
    torch.save({"format": "something-else"}, path)
    with pytest.raises(ModelError, match="not an RGS motion checkpoint"):
        load_checkpoint(path)


def test_numpy_inference_equals_the_torch_model(batch, robot):
    model, b = batch
    fast = NumpyMotion.from_model(model)
    limits = limits_tensor(robot)
    with torch.no_grad():
        probs = torch.softmax(model.logits(b["f"]), -1).double().numpy()
        ys = model.decode_all(b["f"]).double().numpy()
    for i in range(len(b["y"])):
        e, h, t = (b[k][i].double().numpy() for k in ("eye", "head", "target"))
        f = fast.features(e, h, t)
        np.testing.assert_allclose(f, b["f"][i].double().numpy(), atol=1e-4)
        np.testing.assert_allclose(fast.probs(f), probs[i], atol=1e-5)
        k = i % model.vq.codes
        y = fast.decode(f, k)
        np.testing.assert_allclose(y, ys[i, k], atol=1e-5)
        for refine in (False, True):
            te, th, tm = final_pose(
                *(torch.as_tensor(a, dtype=torch.float64)[None] for a in (e, h, t, y)),
                limits.double(),
                torch.tensor(OFFSET, dtype=torch.float64),
                refine,
            )
            ne, nh, nm = final_pose_np(e, h, t, y, limits.double().numpy(), np.array(OFFSET), refine)
            np.testing.assert_allclose(ne, te[0].numpy(), atol=1e-9)
            np.testing.assert_allclose(nh, th[0].numpy(), atol=1e-9)
            assert list(nm) == tm[0].tolist()
