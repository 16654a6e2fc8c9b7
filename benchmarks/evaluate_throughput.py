"""Walker-v0 env steps per second through `evaluate` on serial, process(2) and dask(2).

Usage: python benchmarks/evaluate_throughput.py [--bodies 16] [--repeats 1] [--decisions 100]

All three executors evaluate the same batch with the same seed in one run; the script checks
they returned identical returns and prints the throughputs side by side with ratios to serial.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from morphdistill import bodies as B
from morphdistill.controllers import init_params
from morphdistill.evaluation import evaluate, make_executor


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bodies", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--decisions", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--backend", default="evogym")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    bodies = [B.random_body(rng) for _ in range(args.bodies)]
    params = np.stack([init_params("global_fc", rng) for _ in bodies])
    kw = dict(repeats=args.repeats, max_decisions=args.decisions, seed=1, backend=args.backend)
    rows, ref = [], None
    for name in ("serial", "process", "dask"):
        with make_executor(name, workers=args.workers) as ex:
            evaluate(
                "walker",
                bodies[:2],
                params[:2],
                executor=ex,
                repeats=1,
                max_decisions=2,
                backend=args.backend,
            )  # warm-up: worker start and imports are not measured
            t0 = time.perf_counter()
            res = evaluate("walker", bodies, params, executor=ex, **kw)
            dt = time.perf_counter() - t0
        if ref is None:
            ref = res.returns
        same = np.array_equal(res.returns, ref)
        label = name if name == "serial" else f"{name}({args.workers})"
        rows.append((label, res.env_steps / dt, same))
    base = rows[0][1]
    print(
        f"Walker-v0, {args.bodies} bodies x {args.repeats} repeats x {args.decisions} decisions, "
        f"backend {args.backend}"
    )
    for label, sps, same in rows:
        print(
            f"  {label:<11} {sps:9.0f} env steps/s   {sps / base:5.2f}x serial   "
            f"identical returns: {'yes' if same else 'NO'}"
        )


if __name__ == "__main__":
    main()
