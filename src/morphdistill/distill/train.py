"""Student training: one readable loop (CleanRL style), checkpoints and a bit-exact resume.

As in the authors' code (docs/paper-facts.md, section 8.2): Adam (lr 1e-3), plain MSE over every
output element (no mask for empty or passive slots), batches of 128 drawn uniformly with
replacement, float64 on the CPU. Validation MSE is measured every `val_every` steps on a fixed,
seeded subset of the validation pairs (the authors used one random validation batch; a fixed
subset makes the curve comparable from point to point).

Randomness: torch's initialization is seeded with `torch.manual_seed(cfg.seed)` (inside
`fork_rng`, so the caller's global state is untouched); batches come from
`default_rng(SeedSequence(seed, (3,)))`; the validation subset from `SeedSequence(seed, (4,))`.
A checkpoint holds the model, the Adam state, the batch generator's state and the step, so a
resumed run ends on exactly the parameters of an uninterrupted one. The batches up to the next
checkpoint are drawn in one generator call (the same numbers as one call per batch).

`dtype = "float32"` (or a GPU) is the fast path (docs/distill.md, "3b. Speed"): the pairs live in
one device tensor, MLP students get their gradient in closed form (`mlp_backward`) instead of
from autograd, a float32 Global Tx on the CPU too (`distill.tx_backward`), and Adam's fused kernel
is called directly (`FusedAdamStep`).
"""

from __future__ import annotations

import json
import logging
import math
import re
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from morphdistill import runs
from morphdistill.distill.config import DistillConfig
from morphdistill.distill.dataset import (
    ACT_SIZE,
    OBS_SIZE,
    PAIR_BYTES,
    Dataset,
    StreamedData,
    StudentData,
    dataset_sizes,
    load_dataset,
    read_pairs,
)
from morphdistill.errors import MorphdistillError
from morphdistill.fileio import atomic_write_bytes, read_jsonl, save_figure
from morphdistill.runs import CKPT_DIR, METRICS_FILE, append_metrics, load_newest_checkpoint

log = logging.getLogger("morphdistill.distill")

BATCH_KEY, VAL_KEY = 3, 4
STUDENT_FILE = "student.npz"
LOSS_PNG = "loss.png"
DATASET_FILE = "dataset.h5"
CKPT_FORMAT = "morphdistill.distill.checkpoint/1"
_CKPT = re.compile(r"^ckpt-(\d{9})\.pt$")
_EVAL_CHUNK = 2048  # validation samples per forward pass (bounds the transformer's memory)
# streamed: the samples whose pairs are read in one pass (7.4 MB of float64 pairs): one HDF5
# selection per batch of 128 costs several times a float64 Global FC step
READ_AHEAD_ROWS = 4096


class TrainError(MorphdistillError, ValueError):
    """Training that cannot start: no samples, or a run asked to shrink below its checkpoint."""


@dataclass
class TrainResult:
    """What `train` leaves behind (`student`: None when trained in memory, `train_student`)."""

    student: Path | None
    step: int
    val_loss: float
    params: np.ndarray


# ---- helpers the loop calls ---------------------------------------------------------------------


def validation_subset(n_val: int, n_samples: int, seed: int) -> np.ndarray:
    """Sorted indices of the fixed validation pairs (all when n_samples is 0 or >= n_val)."""
    if n_samples == 0 or n_samples >= n_val:
        return np.arange(n_val)
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(VAL_KEY,)))
    return np.sort(rng.choice(n_val, size=n_samples, replace=False))


def mse_over(model, data: StudentData, dtype=None, device=None, predict=None) -> float:
    """Mean squared error over every output element of every sample of `data` (computed in the
    model's `dtype` on `device`; None: float64 on the CPU, as the paper). `predict(x)`, when
    given, stands for `model(x)` (`tx_backward.tx_predict`)."""
    import torch

    total, count = 0.0, 0
    with torch.no_grad():
        for s in range(0, len(data), _EVAL_CHUNK):
            x, y = data.batch(np.arange(s, min(len(data), s + _EVAL_CHUNK)))
            x, y = torch.from_numpy(x), torch.from_numpy(y)
            if dtype is not None:
                x, y = x.to(device, dtype), y.to(device, dtype)
            err = (model(x) if predict is None else predict(x)) - y
            total += float((err**2).sum())
            count += err.numel()
    return total / max(count, 1)


def resolve_device(name: str) -> str:
    """`auto` -> cuda when torch sees a GPU, else cpu; `cuda` without a GPU raises TrainError."""
    from morphdistill.validation import resolve_device as resolve

    return resolve(name, TrainError)


def torch_dtype(name: str):
    import torch

    return {"float64": torch.float64, "float32": torch.float32}[name]


class _Batches:
    """Draws the training batches: the paper's path (float64 numpy batches, uniform over pairs)
    stays exactly as before; float32 / GPU keep the pairs as device tensors; `per_teacher`
    balances the teachers; `actuators` adds the mask of each pair's actuator slots.

    With `data` a `StreamedData` every batch is read from the dataset file instead, and its
    tensors are built as the in-memory path builds them for the whole set (the same casts), so
    each step sees the same numbers."""

    def __init__(
        self, cfg: DistillConfig, data: StudentData | StreamedData, teacher: np.ndarray | None
    ) -> None:
        import torch

        self.cfg, self.data = cfg, data
        self.device = resolve_device(cfg.device)
        self.dtype = torch_dtype(cfg.dtype)
        self.legacy = cfg.dtype == "float64" and self.device == "cpu"
        self.stream = getattr(data, "streamed", False)
        self._ahead = 0  # streamed: batches left of those read ahead
        self.tensors, self.rows, self.mask = None, None, None
        self.layers = None  # (weight, bias) of each layer when `backward` uses `mlp_backward`
        self.tx = None  # the transformer's tensors when `backward` uses `tx_backward`
        self.tx_threads = max(1, cfg.torch_threads)  # its batch split over that many threads
        # a global student off the paper's path takes its batches as packed rows (`_row_batch`)
        self.packed = not self.legacy and data.kind != "modular_fc"
        self.masked = masked = cfg.loss == "actuators" and data.kind != "modular_fc"
        self.cols = (OBS_SIZE, OBS_SIZE + ACT_SIZE)  # where the targets and the mask start in a row
        # streamed: each batch's rows and mask are read and built in `_row_batch`, `_batch_mask`
        if masked and not self.stream:
            from morphdistill.distill.dataset import active_mask

            mask = active_mask(data.obs)
        if self.packed and not self.stream:
            # inputs, targets (and the mask) side by side in one tensor: one gather per batch
            # cast while concatenating: no float64 copy of the whole set (2.3M pairs: 4.7 GB)
            parts = [data.obs, data.act, *([mask] if masked else [])]
            host = np.float32 if cfg.dtype == "float32" else np.float64
            rows = np.concatenate(parts, axis=1, dtype=host, casting="same_kind")
            self.rows = torch.from_numpy(rows).to(self.device, self.dtype)
            a, b = self.cols
            self.tensors = (self.rows[:, :a], self.rows[:, a:b])
            self.mask = self.rows[:, b:] if masked else None
        elif masked and not self.stream:
            self.mask = torch.from_numpy(mask).to(self.device, self.dtype)
        if cfg.sampling == "per_teacher":
            teacher = np.asarray(teacher, np.int64)
            self.order = np.argsort(teacher, kind="stable")
            who, self.counts = np.unique(teacher, return_counts=True)
            self.starts = np.concatenate([[0], np.cumsum(self.counts)[:-1]])
            self.each = max(1, cfg.batch_size // len(who))

    def read_ahead(self, block: np.ndarray) -> None:
        """Streamed: before the first of each `READ_AHEAD_ROWS // batch_size` batches of `block`
        (the batches still to come, (K, batch)), read their pairs from the file in one pass."""
        if not self.stream:
            return
        if self._ahead == 0:
            group = block[: max(1, READ_AHEAD_ROWS // self.cfg.batch_size)]
            self.data.read_ahead(group)
            self._ahead = len(group)
        self._ahead -= 1

    def indices(self, rng: np.random.Generator, count: int | None = None) -> np.ndarray:
        """One batch's sample indices, or with `count` the next `count` batches' (count, batch)
        in one generator call: the same numbers as `count` calls, and the same generator state
        after them (numpy draws element by element from one stream)."""
        shape = (1 if count is None else count, 1)
        if self.cfg.sampling == "per_teacher":
            highs = np.tile(np.repeat(self.counts, self.each), shape)
            idx = self.order[np.repeat(self.starts, self.each) + rng.integers(0, highs)]
        else:
            idx = rng.integers(0, len(self.data), size=(shape[0], self.cfg.batch_size))
        return idx[0] if count is None else idx

    def loss(self, model, idx: np.ndarray):
        import torch

        if self.tensors is not None and self.data.kind != "global_tx":
            it = torch.from_numpy(idx).to(self.device)
            x, y = self.tensors[0].index_select(0, it), self.tensors[1].index_select(0, it)
        else:
            xn, yn = self.data.batch(idx)
            x, y = torch.from_numpy(xn), torch.from_numpy(yn)
            if not self.legacy:
                x, y = x.to(self.device, self.dtype), y.to(self.device, self.dtype)
        err2 = (model(x) - y) ** 2
        if not self.masked:
            return torch.mean(err2)  # every element, no mask (the paper)
        m = self._batch_mask(idx)
        return (err2 * m).sum() / m.sum().clamp_min(1.0)

    def _batch_mask(self, idx: np.ndarray):
        """The actuator mask (B, 25) of batch `idx`, in the training dtype on the device."""
        import torch

        if self.mask is not None:
            return self.mask.index_select(0, torch.from_numpy(idx).to(self.device))
        from morphdistill.distill.dataset import active_mask

        mask = active_mask(self.data.pairs(idx)[0])  # streamed: the batch just read
        return torch.from_numpy(mask).to(self.device, self.dtype)

    def backward(self, model, idx: np.ndarray):
        """The loss of batch `idx` (detached), its gradient left in each parameter's `.grad`.

        float64 on the CPU (the paper's path, bit for bit as before) and the transformer on a GPU
        use autograd. float32 / GPU MLP students (Global FC, its wider / deeper variants, Modular
        FC; `self.layers` set by `closed_form`) use `mlp_backward`, the same gradient written out:
        autograd's per-node overhead is most of such a small step (tested against autograd).
        A float32 Global Tx on the CPU (`self.tx` set by `closed_form`) uses `tx_backward`, the
        transformer's step written out the same way (tested against autograd)."""
        import torch

        if self.tx is not None:
            from morphdistill.distill.tx_backward import tokens_from_rows, tx_backward

            x, y, m = self._row_batch(idx)
            x = tokens_from_rows(x)
            if self.tx_threads == 1:
                return tx_backward(self.tx, x, y, m)
            with torch_threads(1):  # a block of the batch per thread, one torch thread each
                return tx_backward(self.tx, x, y, m, threads=self.tx_threads)
        if self.layers is None:
            with self.attention():
                loss = self.loss(model, idx)
            model.zero_grad()
            loss.backward()
            return loss.detach()

        if self.packed:
            return mlp_backward(self.layers, *self._row_batch(idx))
        # modular (or float64 global batches made closed-form by hand): assembled in numpy
        xn, yn = self.data.batch(idx)
        x = torch.from_numpy(xn).to(self.device, self.dtype)
        y = torch.from_numpy(yn).to(self.device, self.dtype)
        return mlp_backward(self.layers, x, y, self._batch_mask(idx) if self.masked else None)

    def _row_batch(self, idx: np.ndarray):
        """(inputs, targets, mask or None) of batch `idx`, gathered from the packed rows (or,
        streamed, the batch's pairs read and packed with the same casts)."""
        import torch

        if self.stream:
            from morphdistill.distill.dataset import active_mask

            obs, act = self.data.pairs(idx)
            parts = [obs, act, *([active_mask(obs)] if self.masked else [])]
            host = np.float32 if self.cfg.dtype == "float32" else np.float64
            packed = np.concatenate(parts, axis=1, dtype=host, casting="same_kind")
            rows = torch.from_numpy(packed).to(self.device, self.dtype)
        else:
            rows = self.rows.index_select(0, torch.from_numpy(idx).to(self.device))
        a, b = self.cols
        return rows[:, :a], rows[:, a:b], (rows[:, b:] if self.masked else None)

    def attention(self):
        """The attention kernel of a step: the paper's path keeps torch's choice; a float32
        transformer on the CPU uses the plain (`MATH`) kernel, about 6% faster per step than the
        flash kernel for 25 tokens of 8 heads of width 8 (measured on one core)."""
        from contextlib import nullcontext

        if self.legacy or self.device != "cpu" or self.data.kind != "global_tx":
            return nullcontext()
        from torch.nn.attention import SDPBackend, sdpa_kernel

        return sdpa_kernel(SDPBackend.MATH)

    def closed_form(self, model) -> None:
        """Use `mlp_backward` for `model` where it applies (float32 / GPU, an MLP student), and
        `tx_backward` for a Global Tx in float32 on the CPU (on a GPU autograd's fused attention
        kernels are kept: the written-out step is measured on the CPU only)."""
        self.layers = None if self.legacy else mlp_layers(model)
        self.tx = None
        if not self.legacy and self.device == "cpu" and self.packed:
            from morphdistill.distill.tx_backward import tx_params

            self.tx = tx_params(model)


def mlp_layers(model) -> list | None:
    """(weight, bias) of each Linear layer of a `sigmoid(MLP) + 0.6` student
    (`controllers.models`: Global FC, its wider / deeper variants, Modular FC: `net` = Linear,
    ReLU, ..., Linear), else None."""
    from torch import nn

    from morphdistill.controllers.models import GlobalFC, GlobalMLP, ModularFC

    if type(model) not in (GlobalFC, GlobalMLP, ModularFC):
        return None
    layers = list(model.net)
    linear = layers[0::2]
    if not all(isinstance(m, nn.Linear) for m in linear) or not all(
        isinstance(m, nn.ReLU) for m in layers[1::2]
    ):
        return None
    return [(m.weight, m.bias) for m in linear]


def mlp_backward(layers: list, x, y, mask=None):
    """Loss of `sigmoid(MLP(x)) + 0.6` (the MLP of `mlp_layers`) against `y`: the mean over every
    element, or with `mask` the masked sum over the mask's sum, as `_Batches.loss`. Its gradient
    is written to each parameter's `.grad` by the chain rule written out (one matrix product per
    weight and per hidden input gradient, autograd's roundings) instead of an autograd graph."""
    import torch

    from morphdistill.controllers.models import ACTION_OFFSET

    with torch.no_grad():
        acts = [x]  # each layer's input; the last entry becomes the squashed output
        for k, (weight, bias) in enumerate(layers):
            z = torch.addmm(bias, acts[-1], weight.t())
            acts.append(z.relu_() if k < len(layers) - 1 else z.sigmoid_())
        out = acts.pop()
        err = out.add(ACTION_OFFSET).sub_(y)
        # the loss, and its gradient w.r.t. the output with autograd's roundings
        if mask is None:
            loss = err.square().mean()
            g = err.mul(2.0 / err.numel())
        else:
            scale = mask.sum().clamp_min(1.0)
            err.mul_(mask)  # mask is 0 / 1: (err * mask)^2 is err^2 * mask
            loss = err.square().sum().div_(scale)
            g = err.mul_(2.0).mul_(scale.reciprocal())
        g = torch.ops.aten.sigmoid_backward(g, out)
        for k in range(len(layers) - 1, -1, -1):
            (weight, bias), a = layers[k], acts[k]
            weight.grad = torch.mm(g.t(), a)
            bias.grad = g.sum(0)
            if k:
                g = torch.ops.aten.threshold_backward(torch.mm(g, weight), a, 0.0)
    return loss


class FusedAdamStep:
    """`optimizer.step()` of a fused `torch.optim.Adam` (one parameter group), calling the kernel
    it calls (`torch._fused_adam_`, after the same step-count increment) on its own state tensors:
    the same update, bit for bit (tested), without `Optimizer.step`'s per-call bookkeeping (hooks,
    profiler ranges, grouping by device and dtype), which costs more than updating a
    7,289-parameter student. The first call is a plain `optimizer.step()` (it creates the state,
    or uses the loaded one); the checkpoint's `optimizer.state_dict()` is unchanged."""

    def __init__(self, optimizer) -> None:
        group = optimizer.param_groups
        if len(group) != 1 or not group[0]["fused"] or group[0]["amsgrad"]:
            raise ValueError("FusedAdamStep needs a fused Adam with one group, no amsgrad")
        self.optimizer, self.params, self.state = optimizer, group[0]["params"], None

    def __call__(self) -> None:
        import torch

        if self.state is None:
            self.optimizer.step()
            st = [self.optimizer.state[p] for p in self.params]
            self.state = [[s[k] for s in st] for k in ("exp_avg", "exp_avg_sq", "step")]
            return
        g = self.optimizer.param_groups[0]
        exp_avg, exp_avg_sq, steps = self.state
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(
            self.params,
            [p.grad for p in self.params],
            exp_avg,
            exp_avg_sq,
            [],
            steps,
            lr=g["lr"],
            beta1=g["betas"][0],
            beta2=g["betas"][1],
            weight_decay=g["weight_decay"],
            eps=g["eps"],
            amsgrad=False,
            maximize=g["maximize"],
        )


def learning_rate(cfg: DistillConfig, step: int) -> float:
    """The learning rate of Adam step `step` (0-based): `cfg.lr`, or with `lr_decay_steps` a half
    cosine from `lr` down to `lr * lr_final`, reached at `lr_decay_steps` and kept after."""
    if not cfg.lr_decay_steps:
        return cfg.lr
    t = min(step, cfg.lr_decay_steps) / cfg.lr_decay_steps
    return cfg.lr * (cfg.lr_final + (1.0 - cfg.lr_final) * 0.5 * (1.0 + math.cos(math.pi * t)))


def checkpoint_path(run: Path, step: int) -> Path:
    """`RUN/checkpoints/ckpt-SSSSSSSSS.pt`."""
    return Path(run) / CKPT_DIR / f"ckpt-{step:09d}.pt"


def save_checkpoint(run: Path, state: dict, keep: int) -> Path:
    """torch.save `state` to a temp file, fsync, rename; keep only the newest `keep`."""
    import torch

    path = checkpoint_path(run, state["step"])
    atomic_write_bytes(path, lambda f: torch.save(state, f))
    runs.prune_checkpoints(runs.list_checkpoints(path.parent, _CKPT), keep)
    return path


def checkpoint_steps(run: Path) -> list[int]:
    """Steps of the checkpoint files in `RUN/checkpoints`, oldest first (by name; not read)."""
    return [step for step, _ in runs.list_checkpoints(Path(run) / CKPT_DIR, _CKPT)]


def load_latest_checkpoint(run: Path, accept=None) -> dict | None:
    """The newest good checkpoint's state, or None if there is none.

    One that does not load is named, renamed `*.corrupt` (kept) and the previous one is tried.
    `accept(state)` may raise to reject one that reads but does not fit the run (tensor shapes,
    optimizer groups, NaN or infinite values): it is treated exactly like a corrupt one.

    Raises:
        TrainError: there are checkpoints but none is good (all are renamed `*.corrupt`).
    """
    steps = checkpoint_steps(run)
    try:
        found = load_newest_checkpoint(
            [checkpoint_path(run, s) for s in steps],
            _read_checkpoint,
            error=TrainError,
            log=log,
            accept=accept,
        )
    except TrainError as exc:
        raise TrainError(
            f"{exc}. The unreadable files were renamed *.corrupt; run --resume again to start "
            "over from step 0"
        ) from None
    return None if found is None else found[0]


def _read_checkpoint(path: Path) -> dict:
    import torch

    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises many kinds on a damaged file (zip, pickle, EOF)
        raise TrainError(f"checkpoint {path} is truncated or corrupt ({exc})") from None
    if not isinstance(state, dict) or state.get("format") != CKPT_FORMAT:
        raise TrainError(f"checkpoint {path} is not a distillation checkpoint ({CKPT_FORMAT})")
    if state.get("step") != int(_CKPT.match(path.name).group(1)):
        raise TrainError(f"checkpoint {path} holds step {state.get('step')!r}, not its name's")
    return state


def _fits(model, optimizer):
    """A check that a checkpoint's model, optimizer and counters load into copies of this run's."""

    def check(state: dict) -> None:
        import copy

        trial = copy.deepcopy(model)
        trial.load_state_dict(state["model"])  # strict: names and shapes
        for name, tensor in state["model"].items():
            if tensor.is_floating_point() and not bool(tensor.isfinite().all()):
                raise ValueError(f"model tensor {name} holds NaN or infinite values")
        opt = type(optimizer)(trial.parameters(), **optimizer.defaults)
        opt.load_state_dict(state["optimizer"])  # group and parameter counts
        for param in trial.parameters():  # Adam's moments must match their parameter
            moments = opt.state.get(param, {})
            for name in ("exp_avg", "exp_avg_sq"):
                if name in moments and tuple(moments[name].shape) != tuple(param.shape):
                    raise ValueError(
                        f"optimizer {name} has shape {tuple(moments[name].shape)} for a "
                        f"parameter of shape {tuple(param.shape)}"
                    )
                if name in moments and not bool(moments[name].isfinite().all()):
                    raise ValueError(f"optimizer {name} holds NaN or infinite values")
        np.random.default_rng(0).bit_generator.state = json.loads(state["rng"])
        int(state["step"]), int(state["loss_count"]), float(state["wall_time"])
        if not math.isfinite(float(state["loss_sum"])):
            raise ValueError(f"loss_sum is {state['loss_sum']!r}; expected a finite number")

    return check


# ---- the loop -----------------------------------------------------------------------------------


@contextmanager
def torch_threads(n: int):
    """Run the block with `n` torch intra-op threads (0: leave them), then restore the count."""
    import torch

    before = torch.get_num_threads()
    if n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def train(
    run: str | Path, cfg: DistillConfig, *, resume: bool = False, extra: list | None = None
) -> TrainResult:
    """Train the student on `RUN/dataset.h5` (plus the DAgger pairs of the files `extra`) with
    `cfg.torch_threads` torch threads; metrics, checkpoints and the student go to `run`.

    A dataset whose pairs take more than `cfg.stream_above_mb` MiB is streamed (`streams`):
    its batches are read from the file, the same parameters bit for bit."""
    run = Path(run)
    with torch_threads(cfg.torch_threads):
        train_set, who, val_set, n_teachers = training_sets(run / DATASET_FILE, cfg, extra)
        try:
            return _fit(cfg, train_set, who, val_set, n_teachers, run, resume)
        finally:
            for part in (train_set, val_set):
                if isinstance(part, StreamedData):
                    part.close()


def train_student(cfg: DistillConfig, data: Dataset) -> TrainResult:
    """Train the student of `cfg.model` on a dataset in memory (`dataset.split_pairs`); nothing
    is written, and the parameters (`.params`) equal those `train` gives on the same pairs."""
    with torch_threads(cfg.torch_threads):
        train_set = StudentData(cfg.model, data.obs_train, data.act_train)
        val_set = _validation_set(cfg, data)
        return _fit(cfg, train_set, data.teacher_train, val_set, len(data.teachers), None, False)


def streams(cfg: DistillConfig, n_pairs: int) -> bool:
    """Whether training on a dataset of `n_pairs` pairs (training and validation) streams its
    batches from the file: when their float64 arrays take more than `cfg.stream_above_mb` MiB
    (0: always)."""
    return n_pairs * PAIR_BYTES > cfg.stream_above_mb * 2**20


def _validation_set(cfg: DistillConfig, data: Dataset) -> StudentData:
    """The fixed validation subset of an in-memory dataset."""
    val_idx = validation_subset(len(data.obs_val), cfg.val_samples, cfg.seed)
    return StudentData(cfg.model, data.obs_val[val_idx], data.act_val[val_idx])


def training_sets(path: Path, cfg: DistillConfig, extra: list | None = None):
    """(training samples, their teachers (N,) or None, validation samples, number of teachers)
    of the dataset file `path` plus the DAgger pairs of the files `extra`, for the student of
    `cfg.model`: in memory (`StudentData`), or streamed from the file (`StreamedData`, see
    `streams`). The teachers of the pairs are read only when `cfg.sampling` needs them."""
    n_train, n_val, n_teachers = dataset_sizes(path)
    if not streams(cfg, n_train + n_val):
        data, obs, act, who = training_pairs(path.parent, extra, path)
        train_set = StudentData(cfg.model, obs, act)
        return train_set, who, _validation_set(cfg, data), len(data.teachers)
    from morphdistill.distill.dataset import load_round

    log.info(
        "streaming batches from %s (%d + %d pairs, %.0f MiB > stream_above_mb = %d)",
        path.name,
        n_train,
        n_val,
        (n_train + n_val) * PAIR_BYTES / 2**20,
        cfg.stream_above_mb,
    )
    parts = [load_round(p) for p in extra or []]  # DAgger's pairs stay in memory
    tail = None
    if parts:
        tail = (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
    train_set = StreamedData(cfg.model, path, "train", tail)
    who = None
    if cfg.sampling == "per_teacher":
        who = np.concatenate([read_pairs(path, "train", teacher_only=True), *[p[2] for p in parts]])
    val_idx = validation_subset(n_val, cfg.val_samples, cfg.seed)
    if len(val_idx) == n_val:  # every validation pair: read in chunks as it is measured
        val_set: StudentData | StreamedData = StreamedData(cfg.model, path, "val")
    else:
        obs, act = read_pairs(path, "val", val_idx)
        val_set = StudentData(cfg.model, obs, act)
    return train_set, who, val_set, n_teachers


def training_pairs(run: Path, extra: list | None = None, path: Path | None = None):
    """(dataset, train obs, train act, train teacher): the dataset's training pairs (of
    `RUN/dataset.h5`, or `path`) plus the DAgger pairs of the files in `extra` (appended in
    order)."""
    data = load_dataset(path if path is not None else run / DATASET_FILE)
    obs, act, who = data.obs_train, data.act_train, data.teacher_train
    if extra:
        from morphdistill.distill.dataset import load_round

        parts = [load_round(p) for p in extra]
        obs = np.concatenate([obs, *[p[0] for p in parts]])
        act = np.concatenate([act, *[p[1] for p in parts]])
        who = np.concatenate([who, *[p[2] for p in parts]])
    return data, obs, act, who


def _fit(
    cfg: DistillConfig,
    train_set: StudentData | StreamedData,
    teacher_train: np.ndarray | None,
    val_set: StudentData | StreamedData,
    n_teachers: int,
    run: Path | None,
    resume: bool,
) -> TrainResult:
    """The training loop: the student of `cfg.model` on the samples `train_set` (teachers
    `teacher_train` (N,) of its pairs, read only with `sampling = "per_teacher"`), validated on
    `val_set`.

    Args:
        n_teachers: the dataset's teachers (for the student file's record and the plot's title).
        run: the run folder (gets `metrics.jsonl`, `checkpoints/`, `student.npz`, `loss.png`), or
            None: in memory, nothing written, no checkpoint.
        resume: continue from the newest readable checkpoint of `run` (from step 0 if none).
    """
    import torch

    from morphdistill.controllers import get_flat, make_model, save_controller

    if len(train_set) == 0:
        raise TrainError(f"the training set has no {cfg.model} samples (no active voxel seen)")

    batches = _Batches(cfg, train_set, teacher_train)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        model = make_model(cfg.model)  # float64, PyTorch's default initialization
    if not batches.legacy:  # initialized in float64 (the same draws), then cast
        model = model.to(batches.device, batches.dtype)
    model.train()
    batches.closed_form(model)
    if batches.legacy:
        optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    else:  # one fused kernel per step: the same update rule, fewer Python calls
        optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr, fused=True)
    adam_step = optimizer.step if batches.legacy else FusedAdamStep(optimizer)
    vkw = {} if batches.legacy else {"dtype": batches.dtype, "device": batches.device}
    if batches.tx is not None:  # validation by the written-out forward too (about 2x eval's)
        from functools import partial

        from morphdistill.distill.tx_backward import tx_predict

        vkw["predict"] = partial(tx_predict, batches.tx, threads=batches.tx_threads)
    rng = np.random.default_rng(np.random.SeedSequence(cfg.seed, spawn_key=(BATCH_KEY,)))
    step, loss_sum, loss_count, wall = 0, 0.0, 0, 0.0

    metrics = run / METRICS_FILE if run is not None else None
    state = load_latest_checkpoint(run, accept=_fits(model, optimizer)) if resume else None
    if state is not None:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        rng.bit_generator.state = json.loads(state["rng"])
        step, loss_sum, loss_count = state["step"], state["loss_sum"], state["loss_count"]
        wall = state["wall_time"]
        if step > cfg.steps:
            raise TrainError(
                f"the newest checkpoint is at step {step}, past steps = {cfg.steps}; "
                "a run cannot shrink (give --steps >= the checkpoint's step)"
            )
        log.info("resumed from step %d", step)
    if metrics is None:
        pass
    elif resume:
        runs.truncate_metrics(metrics, "step", step)  # lines past the checkpoint come again
    else:
        metrics.unlink(missing_ok=True)

    # the interval's loss sum stays on the device (no host sync per step), in float64 as before
    loss_sum = torch.tensor(loss_sum, dtype=torch.float64, device=batches.device)
    start, val_loss = step, float("nan")
    t0 = time.perf_counter() - wall
    from morphdistill.progress import progress_bar

    bar = progress_bar(cfg.steps, step, "distill")  # off with `distill --no-progress`
    block = np.empty((0, cfg.batch_size), np.int64)  # batches drawn ahead
    while step < cfg.steps:
        if len(block) == 0:  # the batches up to the next checkpoint at once (the same stream)
            ahead = min(cfg.steps, (step // cfg.checkpoint_every + 1) * cfg.checkpoint_every)
            block = batches.indices(rng, ahead - step)
        batches.read_ahead(block)
        idx, block = block[0], block[1:]
        if cfg.lr_decay_steps:
            optimizer.param_groups[0]["lr"] = learning_rate(cfg, step)
        loss = batches.backward(model, idx)
        adam_step()
        step += 1
        loss_sum += loss
        loss_count += 1

        last = step == cfg.steps
        if step % cfg.val_every == 0 or last:
            model.eval()
            val_loss = mse_over(model, val_set, **vkw)
            model.train()
            row = {
                "step": step,
                "train_loss": loss_sum.item() / loss_count,
                "val_loss": val_loss,
                "wall_time": time.perf_counter() - t0,
            }
            if metrics is not None:
                append_metrics(metrics, [row])
            log.info("step %d: train %.6g, val %.6g", step, row["train_loss"], val_loss)
            loss_sum.zero_()
            loss_count = 0
            bar.update(step - bar.n)
            bar.set_postfix(val=f"{val_loss:.4g}", refresh=False)
        if run is not None and (step % cfg.checkpoint_every == 0 or last):
            save_checkpoint(
                run,
                {
                    "format": CKPT_FORMAT,
                    "step": step,
                    "model": model.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "rng": json.dumps(rng.bit_generator.state),
                    "loss_sum": loss_sum.item(),
                    "loss_count": loss_count,
                    "wall_time": time.perf_counter() - t0,
                },
                cfg.keep_checkpoints,
            )

    bar.close()
    if step == start:  # resumed a finished run: measure the final model again
        model.eval()
        val_loss = mse_over(model, val_set, **vkw)
    params = get_flat(model)
    meta = {
        "source": "distill",
        "teachers": cfg.teachers,
        "n_teachers": n_teachers,
        "steps": step,
        "val_loss": val_loss,
        "seed": cfg.seed,
    }
    if run is None:
        return TrainResult(None, step, val_loss, params)
    student = save_controller(run / STUDENT_FILE, cfg.model, params, meta)
    title = f"{cfg.model} student, {n_teachers} teachers"
    plot_losses(metrics, run / LOSS_PNG, title=title)
    return TrainResult(student, step, val_loss, params)


def read_metrics(path: str | Path) -> list[dict]:
    """Parsed `metrics.jsonl` lines (a torn last line is skipped)."""
    return read_jsonl(path)


def plot_losses(metrics: str | Path, out: str | Path, title: str = "") -> Path:
    """Train (interval mean) and validation MSE against step, log scale; written atomically."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    rows = read_metrics(metrics)
    out = Path(out)
    fig, ax = plt.subplots(figsize=(6, 4))
    if rows:
        steps = [r["step"] for r in rows]
        ax.plot(steps, [r["train_loss"] for r in rows], label="train (interval mean)")
        ax.plot(steps, [r["val_loss"] for r in rows], label="validation")
        ax.set_yscale("log")
        ax.legend()
    ax.set_xlabel("step")
    ax.set_ylabel("MSE")
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)
    return out
