"""CPU cost of the pieces the study presets are made of, to size and project them
(docs/studies.md). Measures CPU seconds (time.process_time, one thread), which on a shared machine
is closer to a quiet machine's wall time than the wall clock is.

    .venv/bin/python benchmarks/study_costs.py [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def train_step_cost(kind: str, steps: int = 20, batch: int = 128) -> float:
    """CPU seconds per Adam step of the distillation loss for student `kind` (batch 128)."""
    import torch

    from morphdistill.controllers import make_model

    torch.set_num_threads(1)
    model = make_model(kind)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)
    if kind == "modular_fc":
        x = torch.from_numpy(rng.normal(size=(batch, 73)))
        y = torch.from_numpy(rng.uniform(0.6, 1.6, size=(batch, 1)))
    elif kind == "global_tx":
        x = torch.from_numpy(rng.normal(size=(batch, 25, 9)))
        y = torch.from_numpy(rng.uniform(0.6, 1.6, size=(batch, 25)))
    else:
        x = torch.from_numpy(rng.normal(size=(batch, 201)))
        y = torch.from_numpy(rng.uniform(0.6, 1.6, size=(batch, 25)))
    for _ in range(3):  # warm up
        loss = torch.mean((model(x) - y) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
    t0 = time.process_time()
    for _ in range(steps):
        loss = torch.mean((model(x) - y) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return (time.process_time() - t0) / steps


def episode_cost(kind: str = "global_fc", n: int = 16, decisions: int = 100) -> float:
    """CPU seconds per 100-decision Walker episode (engine, serial, batch of n bodies)."""
    from morphdistill import bodies as B
    from morphdistill.controllers import init_params
    from morphdistill.evaluation import evaluate

    rng = np.random.default_rng(0)
    bodies = [B.random_body(rng) for _ in range(n)]
    params = np.stack([init_params(kind, rng) for _ in bodies])
    evaluate("walker", bodies, params, kind=kind, repeats=1, seed=0, max_decisions=5)  # compile
    t0 = time.process_time()
    evaluate("walker", bodies, params, kind=kind, repeats=1, seed=1, max_decisions=decisions)
    return (time.process_time() - t0) / n * (100 / decisions)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = {}
    for kind in ("global_fc", "modular_fc", "global_tx"):
        rows[f"train step {kind} (batch 128), CPU s"] = train_step_cost(kind)
    rows["episode global_fc (100 decisions), CPU s"] = episode_cost("global_fc")
    rows["episode global_tx (100 decisions), CPU s"] = episode_cost("global_tx", n=8, decisions=50)
    rows["load average (1 min) while measuring"] = os.getloadavg()[0]
    for k, v in rows.items():
        print(f"{k:48s} {v:.4g}")
    if args.json:
        with open(args.json + ".tmp", "w") as f:
            json.dump(rows, f, indent=1)
        os.replace(args.json + ".tmp", args.json)


if __name__ == "__main__":
    main()
