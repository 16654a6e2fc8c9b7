"""TD3 throughput: env transitions/s, gradient steps/s, and the paper preset's projected cost.

Usage:
    python benchmarks/td3_throughput.py [--quick] [--bodies biped worm triped block]
        [--backend engine] [--json PATH]

Measured in one run, on this machine, with the paper preset's networks (Global FC actor,
critics 256-256, batch 256, torch 1 thread, engine 1 numba thread as in `train-td3`):

1. env: the bodies' vectorised env alone (one engine batch, random actions, full 100-decision
   episodes with auto-reset): transitions/s (one transition = one body's decision = 5 env steps).
2. grad: SB3 TD3 `train` on a filled replay buffer: gradient steps/s (a critic update per step,
   the actor and targets every 2nd).
3. loop: `learn` past learning_starts (collect + one gradient step per transition): transitions/s.

The projection for the paper preset (1e6 transitions, learning_starts 25e3, an evaluation of
5 episodes x 100 decisions per body every 1e4) adds the parts: warm-up transitions at the env
rate, the rest at the loop rate, evaluations at the env rate. It is a projection, not a run.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from table import write_rows  # benchmarks/ is on sys.path when a script runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small run, about a minute")
    ap.add_argument("--bodies", nargs="+", default=["biped", "worm", "triped", "block"])
    ap.add_argument("--backend", default="engine")
    ap.add_argument("--json", default=None, metavar="PATH", help="also write `make bench` rows")
    args = ap.parse_args()
    # As `train-td3` runs the engine: one numba thread (its OpenMP threads spin after every call).
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    import torch

    from morphdistill import bodies as B
    from morphdistill.rl.agent import build_model
    from morphdistill.rl.config import TD3Config, load_config
    from morphdistill.rl.env import BodiesVecEnv
    from morphdistill.rl.run import eval_steps

    torch.set_num_threads(1)
    env_steps, grad_steps, loop_steps = (40, 200, 40) if args.quick else (200, 2000, 200)
    bodies = [B.resolve_body(b) for b in args.bodies]
    k = len(bodies)
    paper = load_config(TD3Config, "paper")
    cfg = load_config(TD3Config, "paper", overrides={"learning_starts": 0, "buffer_size": 100_000})
    env = BodiesVecEnv("walker", bodies, seed=0, backend=args.backend)
    rng = np.random.default_rng(0)
    try:
        # Warm-up (engine compile cache load, first-call overheads): not measured.
        env.reset()
        env.step(rng.uniform(0.6, 1.6, (k, 25)))

        # 1. the env alone
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(env_steps):
            env.step(rng.uniform(0.6, 1.6, (k, 25)))
        env_rate = env_steps * k / (time.perf_counter() - t0)
        env_cpu = env_steps * k / (time.process_time() - c0)

        # 2. gradient steps on a filled buffer (random transitions from the env)
        model = build_model(env, cfg)
        model.learning_starts = 10**9  # fill only: random actions, no training
        model.learn(total_timesteps=max(cfg.batch_size, 64 * k), log_interval=None)
        model.train(gradient_steps=10, batch_size=cfg.batch_size)  # warm-up
        t0, c0 = time.perf_counter(), time.process_time()
        model.train(gradient_steps=grad_steps, batch_size=cfg.batch_size)
        grad_rate = grad_steps / (time.perf_counter() - t0)
        grad_cpu = grad_steps / (time.process_time() - c0)

        # 3. the training loop past learning_starts
        model.learning_starts = 0
        t0, c0 = time.perf_counter(), time.process_time()
        model.learn(total_timesteps=loop_steps * k, reset_num_timesteps=False, log_interval=None)
        loop_rate = loop_steps * k / (time.perf_counter() - t0)
        loop_cpu = loop_steps * k / (time.process_time() - c0)
    finally:
        env.close()

    n_evals = len(eval_steps(paper, k))
    eval_transitions = n_evals * k * paper.eval_episodes * 100

    def project(env_r: float, loop_r: float) -> float:
        return (
            paper.learning_starts / env_r
            + (paper.steps - paper.learning_starts) / loop_r
            + eval_transitions / env_r
        ) / 3600

    hours, hours_cpu = project(env_rate, loop_rate), project(env_cpu, loop_cpu)
    # Fig. 3 left: 3 repetitions of (one isolated run per body + one joint run), same budget each.
    fig3_hours = 3 * (k + 1) * hours
    names = "+".join(args.bodies)
    load = os.getloadavg()[0]
    print(
        f"TD3 on {names} ({k} bodies, one {args.backend} batch), torch 1 thread, load average "
        f"{load:.1f} on {os.cpu_count()} cores; rates per wall second (per CPU second)"
    )
    print(f"  env alone       {env_rate:8.1f} ({env_cpu:.1f}) transitions/s, 5 env steps each")
    print(f"  gradient steps  {grad_rate:8.1f} ({grad_cpu:.1f}) steps/s (batch 256)")
    print(f"  training loop   {loop_rate:8.1f} ({loop_cpu:.1f}) transitions/s (1 grad step each)")
    print(
        f"  projected: paper preset (1e6 transitions, {n_evals} evaluations) {hours:.1f} h per run "
        f"({hours_cpu:.1f} h of CPU); Fig. 3 left (3 x ({k} isolated + 1 joint) runs) "
        f"{fig3_hours:.0f} h"
    )
    if args.json:
        note = f"{names}, {args.backend}, torch 1 thread, load {load:.1f}" + (
            ", --quick" if args.quick else ""
        )
        rows = [
            {
                "figure": "TD3 env transitions/s (4 bodies, one batch)",
                "value": round(env_rate, 1),
                "unit": "transitions/s",
                "goal": "",
                "met": None,
                "note": note + f"; 1 transition = 5 env steps; {env_cpu:.1f} per CPU second",
            },
            {
                "figure": "TD3 gradient steps/s",
                "value": round(grad_rate, 1),
                "unit": "steps/s",
                "goal": "",
                "met": None,
                "note": note + f"; batch 256, critics 256-256; {grad_cpu:.1f} per CPU second",
            },
            {
                "figure": "TD3 training loop transitions/s",
                "value": round(loop_rate, 1),
                "unit": "transitions/s",
                "goal": "",
                "met": None,
                "note": note + f"; 1 gradient step per transition; {loop_cpu:.1f} per CPU second",
            },
            {
                "figure": "TD3 paper preset, projected",
                "value": round(hours, 2),
                "unit": "h",
                "goal": "",
                "met": None,
                "note": f"1e6 transitions, {n_evals} evaluations; projected from the wall rates "
                f"above, not run ({hours_cpu:.1f} h of CPU); Fig. 3 left = {fig3_hours:.0f} h",
            },
        ]
        write_rows(args.json, rows)


if __name__ == "__main__":
    main()
