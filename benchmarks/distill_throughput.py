"""Distillation training speed: steps/s of the three students against a plain torch loop, side by
side in one run (issue 10, item 3).

    python benchmarks/distill_throughput.py [--quick] [--json PATH] [--device cpu|cuda|auto]
        [--omp-wait passive|active|env] [--models global_fc,modular_fc,global_tx]

For each student (Global FC, Modular FC, Global Tx) on one synthetic dataset of real shape
(201-value global views, 25-slot targets; batch 128):

* `plain torch`: the loop a new user writes: a float64 module, `torch.optim.Adam()` defaults,
  numpy batches converted per step (the paper's code does this);
* `distill float64`: `morphdistill.distill.train.train` with the paper's config (bit for bit the
  results of earlier versions);
* `distill float32`: the same with `dtype = "float32"` (device tensors, fused Adam);
* `together x12`: 12 Global FC students trained at once (`distill.together.train_together`),
  reported per student-step;
* Global Tx only: `distill float32, autograd`: float32 with autograd's step (the path before
  `distill.tx_backward`), and `distill float32, 2 threads`: the written-out step with
  `torch_threads = 2`.

`OMP_WAIT_POLICY` is set to PASSIVE for this process unless given (`--omp-wait`; it is read when
torch loads its OpenMP runtime, so it is set before torch is imported): on a machine shared with
other jobs two threads that spin while they wait for each other ran 10x slower than one; the
one-thread rows do not use it. On a machine of one's own, `--omp-wait active` may be faster.

Every variant runs the same number of steps in the same process, one after the other, with one
torch thread (the config default) unless named, so the ratios are measured side by side. 100k-step
times are projected from the measured rate. Each variant's `cpu` column is the process's CPU time
over its wall time: below 1 for a one-thread variant, the machine gave this process only that
share of a core (other jobs), and `per cpu-s` (steps/s divided by it) is what a core of its own
would have done. The written-out Tx step's numba loops are compiled (or loaded from numba's
cache) by a 2-step run before the timed ones. Rows for `make bench` go to `--json` (see
`benchmarks/table.py` for the rows' contract).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from table import write_rows  # benchmarks/ is on sys.path when a script runs

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "distill"))


def _dataset(folder: Path) -> Path:
    from distill_synthetic import synthetic_dataset

    from morphdistill.distill.config import DistillConfig, load_config
    from morphdistill.distill.run import CONFIG_FILE, KIND

    run = folder / "base"
    run.mkdir()
    synthetic_dataset(run / "dataset.h5", n_teachers=20, pairs_each=1000, seed=0)
    cfg = load_config(DistillConfig, "paper")
    doc = {
        "kind": KIND,
        "map": "synthetic",
        "task": "walker",
        "n_teachers": 20,
        "config": dataclasses.asdict(cfg),
        "versions": {},
    }
    (run / CONFIG_FILE).write_text(json.dumps(doc))
    return run


def plain_loop(kind: str, obs: np.ndarray, act: np.ndarray, steps: int) -> float:
    """steps/s of the naive loop (float64, numpy batches, default Adam)."""
    import torch

    from morphdistill.controllers import make_model
    from morphdistill.distill.dataset import StudentData

    data = StudentData(kind, obs, act)
    model = make_model(kind)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        x, y = data.batch(rng.integers(0, len(data), size=128))
        loss = torch.mean((model(torch.from_numpy(x)) - torch.from_numpy(y)) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
        loss.item()
    return steps / (time.perf_counter() - t0)


def distill_rate(
    base: Path, folder: Path, kind: str, steps: int, tag="", val_every: int = 100, **changes
) -> float:
    """steps/s of `train`, its validation (every 100 steps and at the end, on 512 pairs, so a
    short Global Tx measurement is not dominated by one validation) and one final checkpoint
    included."""
    from morphdistill.distill.run import fork_run, read_run
    from morphdistill.distill.train import read_metrics, train

    _, cfg = read_run(base)
    cfg = dataclasses.replace(
        cfg,
        model=kind,
        steps=steps,
        checkpoint_every=steps,
        val_every=val_every,
        val_samples=512,
        **changes,
    )
    name = "-".join(f"{k}={v}" for k, v in sorted(changes.items()))
    out = folder / f"{kind}-{name or 'paper'}{tag}"
    fork_run(base, out, cfg)
    train(out, cfg)
    return steps / read_metrics(out / "metrics.jsonl")[-1]["wall_time"]


def together_rate(base: Path, folder: Path, n: int, steps: int, dtype: str) -> float:
    """student-steps/s of `n` Global FC students trained together: its loop and validations (the
    last metrics line's wall time), as `distill_rate` counts; loading the datasets before and
    the students' files and plots after are left out, as there."""
    from morphdistill.distill.run import fork_run, read_run
    from morphdistill.distill.together import train_together
    from morphdistill.distill.train import read_metrics

    _, cfg = read_run(base)
    runs, cfgs = [], []
    for i in range(n):
        c = dataclasses.replace(
            cfg, steps=steps, checkpoint_every=steps, dtype=dtype, val_every=100, val_samples=512
        )
        runs.append(fork_run(base, folder / f"tog-{dtype}-{i}", c))
        cfgs.append(c)
    train_together(runs, cfgs)
    return n * steps / read_metrics(runs[-1] / "metrics.jsonl")[-1]["wall_time"]


def autograd_tx(fn, *a, **kw):
    """`fn(*a, **kw)` with the float32 Global Tx step left to autograd (as before
    `distill.tx_backward`)."""
    from morphdistill.distill import tx_backward

    keep = tx_backward.tx_params
    tx_backward.tx_params = lambda model: None
    try:
        return fn(*a, **kw)
    finally:
        tx_backward.tx_params = keep


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer steps (a few minutes)")
    p.add_argument("--json", default=None, metavar="PATH", help="write make-bench rows")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"))
    p.add_argument(
        "--omp-wait",
        default="passive",
        choices=("passive", "active", "env"),
        help="OMP_WAIT_POLICY for the 2-thread row (env: leave the environment's)",
    )
    p.add_argument(
        "--models",
        default="global_fc,modular_fc,global_tx",
        help="comma-separated students to measure (default all three; e.g. global_tx alone for "
        "its rows on an idle machine)",
    )
    args = p.parse_args(argv)
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    if not models or set(models) - {"global_fc", "modular_fc", "global_tx"}:
        p.error(f"--models takes global_fc, modular_fc, global_tx; got {args.models!r}")
    if args.omp_wait != "env":
        if "torch" in sys.modules:
            raise SystemExit("--omp-wait must be applied before torch is imported")
        os.environ["OMP_WAIT_POLICY"] = args.omp_wait.upper()
    import torch

    torch.set_num_threads(1)
    from morphdistill.distill.dataset import load_dataset
    from morphdistill.distill.train import resolve_device

    device = resolve_device(args.device)
    steps = {"global_fc": 3000, "modular_fc": 1000, "global_tx": 40}
    if not args.quick:
        steps = {k: v * 4 for k, v in steps.items()}
    steps = {k: v for k, v in steps.items() if k in models}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        base = _dataset(folder)
        data = load_dataset(base / "dataset.h5")
        rates: dict[str, dict[str, float]] = {}
        share: dict[tuple[str, str], float] = {}  # (kind, variant) -> CPU time / wall time

        def measure(kind, name, fn, *a, **kw):
            c0, t0 = time.process_time(), time.perf_counter()
            rates.setdefault(kind, {})[name] = fn(*a, **kw)
            share[kind, name] = (time.process_time() - c0) / (time.perf_counter() - t0)

        for kind, n in steps.items():
            if kind == "global_tx":  # numba compiles (or loads) the step's loops once: not timed
                distill_rate(base, folder, kind, 2, "-warm", dtype="float32")
            measure(kind, "plain torch", plain_loop, kind, data.obs_train, data.act_train, n)
            measure(kind, "distill float64", distill_rate, base, folder, kind, n)
            measure(kind, "distill float32", distill_rate, base, folder, kind, n, dtype="float32")
            if device != "cpu":
                measure(
                    kind,
                    f"distill float32 {device}",
                    distill_rate,
                    *(base, folder, kind, n),
                    dtype="float32",
                    device=device,
                )
        if "global_tx" in steps:
            measure(
                "global_tx",
                "distill float32, autograd",
                autograd_tx,
                distill_rate,
                *(base, folder, "global_tx", steps["global_tx"], "-autograd"),
                dtype="float32",
            )
            measure(
                "global_tx",
                "distill float32, 2 threads",
                distill_rate,
                *(base, folder, "global_tx", steps["global_tx"]),
                dtype="float32",
                torch_threads=2,
            )
        if "global_fc" in steps:
            measure(
                "global_fc",
                "together x12 float32 (per student)",
                together_rate,
                *(base, folder, 12, steps["global_fc"], "float32"),
            )
    print(
        f"torch {torch.__version__}, 1 thread unless named, batch 128, device {device}, load "
        f"average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores, OMP_WAIT_POLICY "
        f"{os.environ.get('OMP_WAIT_POLICY', 'unset')}; steps/s"
    )
    for kind, r in rates.items():
        plain = r["plain torch"]
        for name, v in r.items():
            c = share[kind, name]
            print(
                f"  {kind:<10} {name:<36} {v:9.1f} steps/s  {v / plain:5.2f}x plain  "
                f"100k steps: {1e5 / v:8.1f} s  cpu {c:4.2f}  per cpu-s {v / c:9.1f}"
            )
    cores = f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}"
    if "global_fc" in rates:
        rows += _fc_rows(rates, share, cores)
    if "global_tx" in rates:
        rows.append(_tx_row(rates, share, cores, device, steps["global_tx"]))
    if "modular_fc" in rates:
        md = 1e5 / rates["modular_fc"]["distill float32"]
        rows.append(
            _row(
                "Modular FC 100k steps, float32",
                md,
                "s",
                "",
                None,
                f"plain torch loop {1e5 / rates['modular_fc']['plain torch']:.0f} s",
            )
        )
    for r in rows:
        print(
            f"{r['figure']}: {r['value']:.1f} {r['unit']} (goal {r['goal'] or '-'}) "
            f"{'' if r['met'] is None else ('met' if r['met'] else 'NOT met')}"
        )
    if args.json:
        write_rows(args.json, rows)
    return 0


def _fc_rows(rates, share, cores) -> list[dict]:
    fc32 = 1e5 / rates["global_fc"]["distill float32"]
    fc_tog = 1e5 / rates["global_fc"]["together x12 float32 (per student)"]
    fc_share = share["global_fc", "distill float32"]
    return [
        _row(
            "Global FC 100k steps, float32",
            fc32,
            "s",
            "<= 30 s",
            fc32 <= 30,
            f"batch 128, 1 thread, {cores}, {fc_share:.2f} of a core; plain torch loop "
            f"{1e5 / rates['global_fc']['plain torch']:.0f} s",
        ),
        _row(
            "Global FC 100k steps, 12 together (per student)",
            fc_tog,
            "s",
            "<= 30 s",
            fc_tog <= 30,
            "train_together, float32",
        ),
    ]


def _tx_row(rates, share, cores, device, steps) -> dict:
    tx_rates = rates["global_tx"]
    two = "distill float32, 2 threads"
    tx_keys = ["distill float32", two]
    if device != "cpu":
        tx_keys = [f"distill float32 {device}"]
    tx_key = max(tx_keys, key=lambda k: tx_rates[k])
    tx = 1e5 / tx_rates[tx_key] / 3600

    def per_cpu_s(name):
        return tx_rates[name] / share["global_tx", name]

    tx_core = 1e5 / per_cpu_s("distill float32") / 3600
    # both cores at the CPU-time rate measured: an upper bound where `cpu` < 2 (the rate per
    # CPU-second drops when both cores are busy: 84% of one thread's at cpu 1.8 here, 95% at 1.0)
    tx_two = 1e5 / (2 * per_cpu_s(two)) / 3600
    return _row(
        f"Global Tx 100k steps, float32 ({device})",
        tx,
        "h",
        "<= 1.5 h",
        tx <= 1.5,
        f"{tx_key}, projected from {steps} steps, {cores}; 1 thread on a core of its own "
        f"(per cpu-s) {tx_core:.2f} h; 2 threads got {share['global_tx', two]:.2f} cores "
        f"(OMP_WAIT_POLICY {os.environ.get('OMP_WAIT_POLICY', 'unset')}), both cores at their "
        f"rate per cpu-s {tx_two:.2f} h (a bound where that is < 2); autograd float32 (before) "
        f"{1e5 / tx_rates['distill float32, autograd'] / 3600:.1f} h; plain torch loop "
        f"{1e5 / tx_rates['plain torch'] / 3600:.1f} h",
    )


def _row(figure, value, unit, goal, met, note):
    return {
        "figure": figure,
        "value": float(value),
        "unit": unit,
        "goal": goal,
        "met": met,
        "note": note,
    }


if __name__ == "__main__":
    raise SystemExit(main())
