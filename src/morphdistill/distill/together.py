"""Several students trained together: one stacked network, one optimizer step for all.

A study often trains many small students (the scaling study's 12 Global FCs on 4 teacher sets;
the 81 fixed-body combinations). Each step of one Global FC is a few microsecond-sized kernels, so
its cost is Python and dispatch, not arithmetic. Stacking S students of the same architecture
(`torch.func.stack_module_state`) and running them with `torch.func.vmap(functional_call)` turns
S small steps into one batched step; Adam is elementwise, so one Adam over the stacked tensors
updates every student exactly as its own Adam would (the same lr and betas; the floating-point
sums of the batched matrix products may differ in the last bits from unbatched ones).

Each student keeps everything that is its own: its run folder, dataset, seed, initialization
(`torch.manual_seed(seed)`), batch generator (SeedSequence(seed, (3,))), validation subset,
loss (`all` or `actuators`) and sampling. At the end each run folder gets what `train` writes:
`metrics.jsonl`, `student.npz`, `loss.png` and a checkpoint in the usual format, so `assess`,
`--resume --steps N` (which continues alone) and everything else work on it. A crash loses the
group's progress (it is not resumed mid-way; rerun it).

The students must share model, steps, batch size, learning rate, dtype, device and val_every;
only `global_fc` and its wider / deeper variants are stacked.

A student whose dataset is above its `stream_above_mb` streams its batches from the file, as
`train` does (`dataset.StreamedData`: the next `READ_AHEAD_ROWS` samples' pairs read in one pass,
each batch's tensors built with the casts of the in-memory path); the parameters, the Adam state
and the metrics are then those of the group loaded, bit for bit. Memory: the read-ahead pairs of
each streamed student (7.4 MB), not its dataset.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from morphdistill.distill.config import DistillConfig
from morphdistill.distill.train import (
    BATCH_KEY,
    CKPT_FORMAT,
    DATASET_FILE,
    LOSS_PNG,
    READ_AHEAD_ROWS,
    STUDENT_FILE,
    TrainError,
    TrainResult,
    _Batches,
    mse_over,
    plot_losses,
    save_checkpoint,
    torch_threads,
    training_sets,
)
from morphdistill.runs import METRICS_FILE, append_metrics

SHARED = ("model", "steps", "batch_size", "lr", "dtype", "device", "val_every", "torch_threads")


def train_together(runs: list[str | Path], cfgs: list[DistillConfig]) -> list[TrainResult]:
    """Train the students of `runs` (each with its `cfgs[i]`) together; see the module docstring.

    Raises:
        TrainError: the configs differ in a shared field, or the model cannot be stacked.
    """
    from morphdistill.controllers.models import is_global

    if len(runs) != len(cfgs) or not runs:
        raise TrainError("give one config per run, and at least one run")
    for name in SHARED:
        values = {getattr(c, name) for c in cfgs}
        if len(values) > 1:
            raise TrainError(f"students trained together must share {name}; got {sorted(values)}")
    if not is_global(cfgs[0].model):
        raise TrainError(f"only global_fc students are trained together; got {cfgs[0].model}")
    with torch_threads(cfgs[0].torch_threads):
        return _together([Path(r) for r in runs], cfgs)


def _together(runs: list[Path], cfgs: list[DistillConfig]) -> list[TrainResult]:
    from morphdistill.distill.dataset import StreamedData

    opened: list[StreamedData] = []
    try:
        return _train_group(runs, cfgs, opened)
    finally:
        for part in opened:
            part.close()


def _train_group(runs: list[Path], cfgs: list[DistillConfig], opened: list) -> list[TrainResult]:
    import torch
    from torch.func import stack_module_state

    from morphdistill.controllers import get_flat, make_model, save_controller
    from morphdistill.distill.dataset import StreamedData

    c0 = cfgs[0]
    students = []
    for run, cfg in zip(runs, cfgs, strict=True):
        train_set, who, val_set, n_teachers = training_sets(run / DATASET_FILE, cfg)
        opened += [part for part in (train_set, val_set) if isinstance(part, StreamedData)]
        batches = _Batches(cfg, train_set, who)
        if batches.tensors is None and not batches.stream:  # float64 on the CPU: tensors too
            batches.tensors = (torch.from_numpy(train_set.obs), torch.from_numpy(train_set.act))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            model = make_model(cfg.model)
        model = model.to(batches.device, batches.dtype)
        rng = np.random.default_rng(np.random.SeedSequence(cfg.seed, spawn_key=(BATCH_KEY,)))
        (run / METRICS_FILE).unlink(missing_ok=True)
        students.append((run, cfg, n_teachers, val_set, batches, model, rng))
    models = [s[5] for s in students]
    params, _ = stack_module_state(models)
    linear = [n[: -len(".weight")] for n in params if n.endswith(".weight")]
    weights = [params[f"{n}.weight"] for n in linear]  # (S, out, in) each
    biases = [params[f"{n}.bias"].unsqueeze(1) for n in linear]  # (S, 1, out)
    streamed = any(s[4].stream for s in students)
    if not streamed:  # all students' pairs in one tensor, so one gather serves the whole batch
        offsets = np.cumsum([0] + [len(s[4].data) for s in students[:-1]])
        x_all = torch.cat([s[4].tensors[0] for s in students])
        y_all = torch.cat([s[4].tensors[1] for s in students])
        m_all = torch.cat(
            [torch.ones_like(s[4].tensors[1]) if s[4].mask is None else s[4].mask for s in students]
        )
    ahead = [np.empty((0, c0.batch_size), np.int64) for _ in students]  # streamed: drawn ahead
    fused = c0.dtype == "float32" or students[0][4].device != "cpu"
    optimizer = torch.optim.Adam(
        list(params.values()), lr=c0.lr, **({"fused": True} if fused else {})
    )

    def forward(x):
        for k, (w, b) in enumerate(zip(weights, biases, strict=True)):
            x = torch.baddbmm(b, x, w.transpose(1, 2))
            if k < len(weights) - 1:
                x = torch.relu(x)
        return torch.sigmoid(x) + 0.6  # the students' squash (controllers.models)

    def stacked(step: int):
        """(x, y, m) of every student's next batch, (S, B, *), each drawn and read on its own."""
        parts = []
        for i, s in enumerate(students):
            if len(ahead[i]) == 0:  # drawn a batch a call, as the loaded group draws them
                k = min(max(1, READ_AHEAD_ROWS // c0.batch_size), c0.steps - step + 1)
                ahead[i] = np.stack([s[4].indices(s[6]) for _ in range(k)])
                if s[4].stream:
                    s[4].data.read_ahead(ahead[i])
            idx, ahead[i] = ahead[i][0], ahead[i][1:]
            parts.append(_student_batch(s[4], idx))
        if len({len(p[0]) for p in parts}) > 1:
            raise TrainError("students trained together must draw batches of one size")
        return tuple(torch.stack(column) for column in zip(*parts, strict=True))

    dev, dt = students[0][4].device, students[0][4].dtype
    s_count = len(students)
    loss_sum = np.zeros(s_count)
    t0 = time.perf_counter()
    val_loss = [float("nan")] * s_count
    for step in range(1, c0.steps + 1):
        if streamed:
            x, y, m = stacked(step)
        else:
            idx = np.concatenate(
                [o + s[4].indices(s[6]) for o, s in zip(offsets, students, strict=True)]
            )
            if len(idx) != s_count * len(idx) // s_count or len(idx) % s_count:
                raise TrainError("students trained together must draw batches of one size")
            it = torch.from_numpy(idx).to(dev)
            x = x_all.index_select(0, it).view(s_count, -1, x_all.shape[1])
            y = y_all.index_select(0, it).view(s_count, -1, y_all.shape[1])
            m = m_all.index_select(0, it).view(s_count, -1, y_all.shape[1])
        per = ((forward(x) - y) ** 2 * m).sum(dim=(1, 2)) / m.sum(dim=(1, 2)).clamp_min(1)
        optimizer.zero_grad()
        per.sum().backward()  # student i's gradient is that of its own loss
        optimizer.step()
        loss_sum += per.detach().cpu().numpy()
        if step % c0.val_every == 0 or step == c0.steps:
            rows = step % c0.val_every or c0.val_every
            for i, (run, _cfg, _, val_set, _, model, _) in enumerate(students):
                _load_slice(model, params, i)
                val_loss[i] = mse_over(model, val_set, dtype=dt, device=dev)
                row = {
                    "step": step,
                    "train_loss": loss_sum[i] / rows,
                    "val_loss": val_loss[i],
                    "wall_time": time.perf_counter() - t0,
                }
                append_metrics(run / METRICS_FILE, [row])
            loss_sum[:] = 0.0
    results = []
    state = optimizer.state
    keys = list(params)
    for i, (run, cfg, n_teachers, _, _, model, rng) in enumerate(students):
        _load_slice(model, params, i)
        single = torch.optim.Adam(
            model.parameters(), lr=cfg.lr, **({"fused": True} if fused else {})
        )
        for k, p in zip(keys, model.parameters(), strict=True):
            st = state[params[k]]
            single.state[p] = {
                "step": st["step"].clone(),
                "exp_avg": st["exp_avg"][i].clone(),
                "exp_avg_sq": st["exp_avg_sq"][i].clone(),
            }
        save_checkpoint(
            run,
            {
                "format": CKPT_FORMAT,
                "step": c0.steps,
                "model": model.state_dict(),
                "optimizer": single.state_dict(),
                "rng": json.dumps(rng.bit_generator.state),
                "loss_sum": 0.0,
                "loss_count": 0,
                "wall_time": time.perf_counter() - t0,
            },
            cfg.keep_checkpoints,
        )
        flat = get_flat(model)
        meta = {
            "source": "distill",
            "teachers": cfg.teachers,
            "n_teachers": n_teachers,
            "steps": c0.steps,
            "val_loss": val_loss[i],
            "seed": cfg.seed,
            "trained_together": len(students),
        }
        student = save_controller(run / STUDENT_FILE, cfg.model, flat, meta)
        plot_losses(run / METRICS_FILE, run / LOSS_PNG, title=f"{cfg.model} student (together)")
        results.append(TrainResult(student, c0.steps, val_loss[i], flat))
    return results


def _load_slice(model, params: dict, i: int) -> None:
    import torch

    with torch.no_grad():
        for name, p in model.named_parameters():
            p.copy_(params[name][i])


def _student_batch(b: _Batches, idx: np.ndarray):
    """(x (B, 201), y (B, 25), mask (B, 25)) of one student's batch `idx`: gathered from its
    tensors, or streamed (read and built with the same casts), in the group's dtype and device."""
    import torch

    if not b.stream:
        it = torch.from_numpy(idx).to(b.device)
        x, y = b.tensors[0].index_select(0, it), b.tensors[1].index_select(0, it)
        m = None if b.mask is None else b.mask.index_select(0, it)
    elif b.packed:  # float32 or a GPU: the rows packed as the loaded path packs the whole set
        x, y, m = b._row_batch(idx)
    else:  # float64 on the CPU: the pairs as they are, the mask cast as the loaded mask is
        xn, yn = b.data.batch(idx)
        x, y = torch.from_numpy(xn), torch.from_numpy(yn)
        m = b._batch_mask(idx) if b.masked else None
    return x, y, torch.ones_like(y) if m is None else m
