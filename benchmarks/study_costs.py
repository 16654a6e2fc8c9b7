"""Unit costs of the pieces a study is made of, measured on this machine (wall seconds, every
piece on its defaults: the serial executor, the engine on all cores, torch's default threads),
for `morphdistill reproduce --plan` (src/morphdistill/experiments/plan.py).

    .venv/bin/python benchmarks/study_costs.py [--write] [--json PATH] [--quick]

Prints each unit cost beside the packaged one (src/morphdistill/presets/unit_costs.toml) and the
load it ran under; `--write` rewrites that file with the new numbers. Each figure is the median
of `--rounds` measurements. Measure alone: another busy process on the machine inflates every
figure.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from table import write_rows  # benchmarks/ is on sys.path when a script runs

ROOT = Path(__file__).resolve().parents[1]
COSTS = ROOT / "src" / "morphdistill" / "presets" / "unit_costs.toml"
TRAIN_KEYS = (
    ("global_fc", "float64"),
    ("global_fc", "float32"),
    ("global_fc_w256_d2", "float32"),
    ("global_fc_w512_d2", "float32"),
    ("modular_fc", "float64"),
    ("modular_fc", "float32"),
    ("global_tx", "float64"),
    ("global_tx", "float32"),
)


def episode_s(task: str, kind: str, n: int, decisions: int) -> float:
    """Wall seconds of one 100-decision episode of `kind`, in a batch of `n` random bodies."""
    from morphdistill import bodies as B
    from morphdistill.controllers import init_params
    from morphdistill.evaluation import evaluate

    rng = np.random.default_rng(0)
    bodies = [B.random_body(rng) for _ in range(n)]
    params = np.stack([init_params(kind, rng) for _ in bodies])
    evaluate(task, bodies, params, kind=kind, repeats=1, seed=0, max_decisions=3)  # compile, warm
    t0 = time.perf_counter()
    evaluate(task, bodies, params, kind=kind, repeats=1, seed=1, max_decisions=decisions)
    return (time.perf_counter() - t0) / n * (100 / decisions)


def train_s(base: Path, folder: Path, model: str, dtype: str, steps: int) -> float:
    """Wall seconds of one step of the real distillation loop (one validation, at the end)."""
    from distill_throughput import distill_rate  # benchmarks/ is on sys.path, as for table

    tag = f"-{time.monotonic_ns()}"
    # validation as a study's students see it: rarely (every 1,000 steps at the laptop preset)
    return 1.0 / distill_rate(base, folder, model, steps, tag=tag, val_every=steps, dtype=dtype)


def td3_s(folder: Path, steps: int) -> float:
    """Wall seconds per transition of a TD3 run on the four fixed bodies (the paper's networks and
    batch; a small buffer), its evaluations included."""
    from morphdistill.rl import TD3Config, load_config, run_td3

    cfg = load_config(
        TD3Config,
        "paper",
        None,
        {
            "steps": steps,
            "learning_starts": steps // 4,
            "buffer_size": 10_000,
            "eval_every": steps,
            "eval_episodes": 1,
        },
    )
    t0 = time.perf_counter()
    run_td3(folder, "walker", ["biped", "worm", "triped", "block"], cfg)
    return (time.perf_counter() - t0) / (4 * steps)


def measure(rounds: int, quick: bool) -> dict[str, dict[str, float]]:
    from distill_throughput import _dataset

    def med(f, *a) -> float:
        return statistics.median(f(*a) for _ in range(rounds))

    out: dict[str, dict[str, float]] = {"episode": {}, "train": {}, "td3": {}}
    for task in ("walker", "bridgewalker"):
        out["episode"][f"{task}_global_fc"] = med(episode_s, task, "global_fc", 32, 100)
        out["episode"][f"{task}_modular_fc"] = med(episode_s, task, "modular_fc", 8, 25)
        out["episode"][f"{task}_global_tx"] = med(
            episode_s, task, "global_tx", 4, 5 if quick else 10
        )
    with tempfile.TemporaryDirectory() as tmp:
        base = _dataset(Path(tmp))
        for model, dtype in TRAIN_KEYS:
            steps = 200 if "tx" in model else 2000
            out["train"][f"{model}_{dtype}"] = med(train_s, base, Path(tmp), model, dtype, steps)
        out["td3"]["transition"] = med(lambda: td3_s(Path(tmp) / f"td3-{time.monotonic_ns()}", 200))
    return out


def write_costs(values: dict[str, dict[str, float]], load: float) -> None:
    lines = COSTS.read_text().split("\n[machine]")[0].rstrip() + "\n"
    lines += "\n[machine]\n"
    lines += f"cores = {os.cpu_count()}\n"
    lines += f'measured = "{dt.date.today().isoformat()}"\n'
    lines += 'command = "benchmarks/study_costs.py --write"\n'
    lines += f"load = {load:.2f}  # 1-minute load average while measuring\n"
    for section in ("episode", "train", "td3"):
        lines += f"\n[{section}]\n"
        for k, v in values[section].items():
            lines += f"{k} = {v:.4g}\n"
    lines += "\n[stage]\noverhead = 2.0\n"
    tmp = COSTS.with_suffix(".tmp")
    tmp.write_text(lines)
    os.replace(tmp, COSTS)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="rewrite presets/unit_costs.toml")
    ap.add_argument("--json", default=None, help="rows for make bench (benchmarks/table.py)")
    ap.add_argument("--quick", action="store_true", help="one round, shorter Global Tx episodes")
    ap.add_argument("--rounds", type=int, default=None, help="rounds per figure (default 3)")
    args = ap.parse_args(argv)
    import tomllib

    old = tomllib.loads(COSTS.read_text())
    rounds = args.rounds or (1 if args.quick else 3)
    load0 = os.getloadavg()[0]
    new = measure(rounds, args.quick)
    load = max(load0, os.getloadavg()[0])
    rows = []
    print(f"unit costs, wall seconds (median of {rounds}; load {load:.2f}):")
    for section, vals in new.items():
        for k, v in vals.items():
            was = old.get(section, {}).get(k)
            ratio = f"{v / was:.2f}x the packaged" if was else "new"
            print(f"  {section}.{k:28s} {v:.4g} s  ({ratio})")
            rows.append(
                {
                    "figure": f"unit cost {section}.{k}",
                    "value": v,
                    "unit": "s",
                    "goal": None,
                    "met": None,
                    "note": f"packaged {was}; load {load:.2f}",
                }
            )
    if args.json:
        write_rows(args.json, rows)
    if args.write:
        write_costs(new, load)
        print(f"wrote {COSTS.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
