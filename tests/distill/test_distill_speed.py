"""The fast float32 training step (issue 10, item 3): the closed-form MLP and transformer
gradients equal autograd's, the direct fused-Adam call equals `optimizer.step()` bit for bit, and
a float32 run resumes bit-exactly."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from distill_synthetic import synthetic_dataset

from morphdistill.controllers import load_controller, make_model
from morphdistill.distill.config import DistillConfig
from morphdistill.distill.dataset import StudentData, load_dataset
from morphdistill.distill.train import (
    FusedAdamStep,
    _Batches,
    checkpoint_path,
    mlp_layers,
    read_metrics,
    torch_threads,
    train,
)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("speed") / "dataset.h5"
    synthetic_dataset(path, seed=0)
    return load_dataset(path)


def _model(kind, dtype):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(5)
        return make_model(kind).to(dtype)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize(
    ("kind", "loss", "sampling"),
    [
        ("global_fc", "all", "pooled"),
        ("global_fc", "actuators", "per_teacher"),
        ("global_fc_w16_d3", "actuators", "pooled"),
        ("modular_fc", "all", "pooled"),
    ],
)
def test_closed_form_gradient_equals_autograd(dataset, dtype, kind, loss, sampling):
    cfg = DistillConfig(model=kind, batch_size=64, loss=loss, sampling=sampling, dtype=dtype)
    data = StudentData(kind, dataset.obs_train, dataset.act_train)
    batches = _Batches(cfg, data, dataset.teacher_train)
    batches.legacy = False  # float64 too: the closed form is exact algebra, so it agrees to ~1e-15
    model = _model(kind, getattr(torch, dtype))
    layers = mlp_layers(model)
    assert layers is not None and len(layers) == len(list(model.parameters())) // 2
    idx = batches.indices(np.random.default_rng(1))

    batches.layers = None  # autograd
    ref_loss = batches.backward(model, idx)
    ref = [p.grad.clone() for p in model.parameters()]
    batches.layers = layers  # closed form
    got_loss = batches.backward(model, idx)
    got = [p.grad for p in model.parameters()]

    tol = 1e-5 if dtype == "float32" else 1e-12
    assert float(got_loss) == pytest.approx(float(ref_loss), rel=tol)
    for g, r in zip(got, ref, strict=True):
        assert g.shape == r.shape and g.dtype == r.dtype
        scale = float(r.abs().max())
        assert scale > 0
        assert float((g - r).abs().max()) <= tol * scale


def _autograd_tx(model, tokens, y, mask):
    from torch.nn.attention import SDPBackend, sdpa_kernel

    model.zero_grad()
    with sdpa_kernel(SDPBackend.MATH):
        err2 = (model(tokens) - y) ** 2
        loss = err2.mean() if mask is None else (err2 * mask).sum() / mask.sum().clamp_min(1.0)
    loss.backward()
    return float(loss.detach()), [p.grad.clone() for p in model.parameters()]


def _perturbed_tx(dtype, score_scale=1.0):
    model = _model("global_tx", dtype)
    gen = torch.Generator().manual_seed(3)
    with torch.no_grad():  # LayerNorm weights away from 1 / 0, so their use is tested too
        for name, p in model.named_parameters():
            if "norm" in name:
                p.add_(0.2 * torch.randn(p.shape, generator=gen, dtype=dtype))
            if "in_proj_weight" in name:
                p.mul_(score_scale)
    return model


@pytest.mark.parametrize("loss", ["all", "actuators"])
@pytest.mark.parametrize("score_scale", [1.0, 40.0])  # 40: scores past exp's range (the fallback)
def test_tx_closed_form_gradient_equals_autograd(dataset, loss, score_scale, monkeypatch):
    from morphdistill.distill import tx_backward as txb

    fallbacks = []
    fast = txb._softmax_

    def spy(s, rs):
        out = fast(s, rs)
        fallbacks.append(out is None)
        return out

    monkeypatch.setattr(txb, "_softmax_", spy)

    cfg = DistillConfig(model="global_tx", batch_size=48, loss=loss, dtype="float32")
    data = StudentData("global_tx", dataset.obs_train, dataset.act_train)
    batches = _Batches(cfg, data, dataset.teacher_train)
    model = _perturbed_tx(torch.float32, score_scale)
    batches.closed_form(model)
    assert batches.tx is not None and batches.layers is None
    idx = batches.indices(np.random.default_rng(1))
    xn, yn = data.batch(idx)
    x, y = torch.from_numpy(xn).float(), torch.from_numpy(yn).float()
    mask = None if batches.mask is None else batches.mask[torch.from_numpy(idx)]
    ref_loss, ref = _autograd_tx(model, x, y, mask)

    for threads in (1, 1, 2, 3):  # again: reuses the buffers; 2, 3: the batch split in blocks
        batches.tx_threads = threads
        got_loss = batches.backward(model, idx)
        got = [p.grad for p in model.parameters()]
        for g, r in zip(got, ref, strict=True):
            assert g.shape == r.shape and g.dtype == r.dtype and bool(g.isfinite().all())
        if score_scale != 1.0:
            # scores of hundreds: float32's rounding of them is amplified by exp, and any two
            # float32 computations (autograd's included) differ by percents; float64 below
            continue
        assert float(got_loss) == pytest.approx(ref_loss, rel=1e-5)
        for g, r in zip(got, ref, strict=True):
            scale = float(r.abs().max())
            assert scale > 0
            assert float((g - r).abs().max()) <= 2e-5 * scale
    assert any(fallbacks) == (score_scale != 1.0)  # the safe softmax ran where it had to

    # float64: the same algebra to ~1e-15 (the float32 path differs by rounding only)
    model64 = _perturbed_tx(torch.float64, score_scale)
    x64, y64 = torch.from_numpy(xn), torch.from_numpy(yn)
    m64 = None if mask is None else mask.double()
    ref_loss, ref = _autograd_tx(model64, x64, y64, m64)
    got_loss = txb.tx_backward(txb.tx_params(model64), x64, y64, m64)
    tol = 1e-11 if score_scale == 1.0 else 1e-8  # large scores: conditioning, as above
    assert float(got_loss) == pytest.approx(ref_loss, rel=tol)
    for p, r in zip(model64.parameters(), ref, strict=True):
        assert float((p.grad - r).abs().max()) <= tol * float(r.abs().max())


def test_tx_predict_equals_the_model(dataset):
    from morphdistill.distill.tx_backward import tx_params, tx_predict

    model = _perturbed_tx(torch.float32).eval()
    data = StudentData("global_tx", dataset.obs_train, dataset.act_train)
    x = torch.from_numpy(data.batch(np.arange(300))[0]).float()
    with torch.no_grad():
        ref = model(x)
    p = tx_params(model)
    for chunk in (256, 300):  # 256 + 44 (two buffer shapes), one chunk
        got = tx_predict(p, x, chunk=chunk)
        assert got.shape == ref.shape == (300, 25)
        assert float((got - ref).abs().max()) <= 1e-5
    with torch_threads(1):  # each chunk on one torch thread, as on the split's threads
        one = tx_predict(p, x, chunk=64)
    for threads in (2, 3):  # chunks handed out to threads in turn: the same values
        assert torch.equal(tx_predict(p, x, chunk=64, threads=threads), one)


def test_only_the_mlp_students_get_the_closed_form():
    assert mlp_layers(make_model("global_tx")) is None
    cfg = DistillConfig()  # float64 on the CPU: the paper's path stays autograd
    batches = _Batches(cfg, StudentData("global_fc", np.zeros((2, 201)), np.ones((2, 25))), [0, 0])
    batches.closed_form(make_model("global_fc"))
    assert batches.layers is None
    tx = StudentData("global_tx", np.zeros((2, 201)), np.ones((2, 25)))
    batches = _Batches(cfg, tx, [0, 0])  # float64: the transformer stays autograd too
    batches.closed_form(make_model("global_tx"))
    assert batches.tx is None


def test_fused_adam_step_equals_optimizer_step():
    a = _model("global_fc", torch.float32)
    b = copy.deepcopy(a)
    opt_a = torch.optim.Adam(a.parameters(), lr=1e-3, fused=True)
    opt_b = torch.optim.Adam(b.parameters(), lr=1e-3, fused=True)
    step_b = FusedAdamStep(opt_b)
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
            pa.grad = torch.randn(pa.shape, generator=gen)
            pb.grad = pa.grad.clone()
        opt_a.step()
        step_b()
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    sa, sb = opt_a.state_dict()["state"], opt_b.state_dict()["state"]
    for i in sa:
        for k in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(sa[i][k], sb[i][k]), (i, k)
    with pytest.raises(ValueError, match="fused Adam"):
        FusedAdamStep(torch.optim.Adam(a.parameters()))


@pytest.mark.parametrize(
    ("kind", "loss", "sampling", "threads"),
    [
        ("global_fc", "actuators", "per_teacher", 1),
        ("modular_fc", "all", "pooled", 1),
        ("global_tx", "actuators", "pooled", 1),
        pytest.param(  # the batch split over 2 threads; ~20 s: make test-full
            "global_tx", "all", "per_teacher", 2, marks=pytest.mark.full
        ),
    ],
)
def test_float32_resume_after_a_crash_is_bit_exact(tmp_path, kind, loss, sampling, threads):
    def cfg(steps):
        return DistillConfig(
            model=kind,
            torch_threads=threads,
            steps=steps,
            batch_size=32,
            val_every=4,
            checkpoint_every=10,
            keep_checkpoints=5,
            val_samples=64,
            seed=2,
            dtype="float32",
            loss=loss,
            sampling=sampling,
        )

    runs = {}
    for name in ("full", "part"):
        runs[name] = tmp_path / name
        runs[name].mkdir()
        synthetic_dataset(runs[name] / "dataset.h5", seed=0)
    ref = train(runs["full"], cfg(30))
    train(runs["part"], cfg(17))
    checkpoint_path(runs["part"], 17).unlink()  # killed after step 17: resumes from step 10
    res = train(runs["part"], cfg(30), resume=True)

    assert res.step == 30 and np.array_equal(res.params, ref.params)
    sa = torch.load(checkpoint_path(runs["full"], 30), weights_only=True)
    sb = torch.load(checkpoint_path(runs["part"], 30), weights_only=True)
    for i, st in sa["optimizer"]["state"].items():
        for k, v in st.items():
            assert torch.equal(v, sb["optimizer"]["state"][i][k]), (i, k)
    assert sa["rng"] == sb["rng"]
    rows = [read_metrics(runs[n] / "metrics.jsonl") for n in ("full", "part")]
    for r in rows[0] + rows[1]:
        r.pop("wall_time")
    assert rows[0] == rows[1] and [r["step"] for r in rows[0]] == [*range(4, 30, 4), 30]
    assert np.array_equal(
        load_controller(runs["full"] / "student.npz")[1],
        load_controller(runs["part"] / "student.npz")[1],
    )


@pytest.mark.parametrize("sampling", ["pooled", "per_teacher"])
def test_batches_drawn_ahead_are_the_batches_drawn_one_by_one(dataset, sampling):
    cfg = DistillConfig(batch_size=12, sampling=sampling)
    data = StudentData("global_fc", dataset.obs_train, dataset.act_train)
    batches = _Batches(cfg, data, dataset.teacher_train)
    one, ahead = np.random.default_rng(7), np.random.default_rng(7)
    expect = np.stack([batches.indices(one) for _ in range(9)])
    got = batches.indices(ahead, 9)
    assert got.shape == expect.shape and np.array_equal(got, expect)
    assert one.bit_generator.state == ahead.bit_generator.state  # what a checkpoint records
    assert len(np.unique(expect)) > 12  # not one batch repeated
