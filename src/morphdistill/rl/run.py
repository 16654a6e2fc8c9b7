"""The TD3 run folder: one SB3 TD3 policy trained on all given bodies at once; resume.

A run folder holds::

    RUN/config.json      kind "td3", task, bodies (as given) and their text forms, the resolved
                         config, package versions
    RUN/log.txt          the run's log, appended across resumes
    RUN/metrics.jsonl    one row per (evaluation, body), see `_eval_rows`
    RUN/actor.npz        the actor at the last evaluation as a Global FC controller file
    RUN/curves.png       this run's per-body evaluation curves
    RUN/checkpoints/     ckpt-SSSSSSSSSS/ (S = transitions): model.zip (SB3: actor, critics, their
                         targets and optimisers), state.npz (replay buffer, random generators, the
                         environments' episodes in progress); the newest `keep_checkpoints`

The loop trains in chunks that end at the evaluation points (`model.learn(..., reset_num_timesteps
=False)` continues exactly where the previous call stopped), evaluates the deterministic actor
through `evaluation.evaluate`, appends the rows, writes the actor, and checkpoints.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import sys
import time
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill import runs
from morphdistill.errors import MorphdistillError
from morphdistill.fileio import atomic_write_bytes, atomic_write_text, read_jsonl
from morphdistill.rl.config import (
    TD3Config,
    TD3ConfigError,
    config_from_dict,
    config_to_dict,
)
from morphdistill.runs import (
    CKPT_DIR,
    CONFIG_FILE,
    METRICS_FILE,
    append_metrics,
    load_newest_checkpoint,
    read_run_doc,
    run_lock,
    run_log,
    versions,
    write_config,
)
from morphdistill.validation import resolve_device

log = logging.getLogger("morphdistill.rl")

KIND = "td3"
ACTOR_FILE = "actor.npz"
CURVES_FILE = "curves.png"
CKPT_FORMAT = "morphdistill.rl.checkpoint/1"
_CKPT = re.compile(r"^ckpt-(\d{10})$")


class TD3RunError(MorphdistillError, ValueError):
    """A run that cannot be created, read or resumed; the message says what to do."""


@dataclass
class TD3Result:
    """Where a run stands after `run_td3` / `resume_td3`.

    Attributes:
        run: the run folder.
        step: transitions trained so far (all bodies together).
        fitness: body label -> fitness at the last evaluation (None where it failed).
        actor: the actor file (a Global FC controller).
    """

    run: Path
    step: int
    fitness: dict[str, float | None]
    actor: Path


# ---------------------------------------------------------------------- seeds and schedule
def env_seed(seed: int) -> np.random.SeedSequence:
    """Root of the training episodes' noise streams."""
    return np.random.SeedSequence(int(seed), spawn_key=(0,))


def eval_seed(seed: int, step: int, body: int) -> int:
    """The `evaluate` seed of body index `body`'s evaluation at `step`."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(1, int(step), int(body)))
    return int(ss.generate_state(1)[0])


def eval_steps(cfg: TD3Config, n_bodies: int) -> list[int]:
    """The transitions at which evaluations happen: 0, then each multiple of eval_every and
    `steps`, each rounded up to a whole vectorised step (n_bodies transitions)."""
    targets = [*range(cfg.eval_every, cfg.steps, cfg.eval_every), cfg.steps]
    return [0, *sorted({math.ceil(t / n_bodies) * n_bodies for t in targets})]


# ---------------------------------------------------------------------- folder helpers
def read_run(run: str | Path) -> tuple[dict[str, Any], TD3Config]:
    """(config.json document, config) of a TD3 run folder.

    Raises:
        TD3RunError: not a TD3 run folder, or its config is unreadable.
    """
    doc, path = read_run_doc(run, KIND, "a TD3 run", "morphdistill train-td3 --out", TD3RunError)
    try:
        return doc, config_from_dict(TD3Config, doc["config"], str(path))
    except (KeyError, TypeError, TD3ConfigError) as exc:
        raise TD3RunError(f"cannot read {path}: {exc}") from None


def _require_sb3() -> None:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise TD3RunError(
            "TD3 needs stable-baselines3 (the `rl` extra): pip install -e '.[rl]' or "
            "pip install 'stable-baselines3>=2.3,<3'"
        ) from None


def _resolve(task: str, bodies: Sequence[str]):
    from morphdistill import bodies as B
    from morphdistill.sim import UnknownTaskError, get_task

    try:
        spec = get_task(task)
    except UnknownTaskError as exc:
        raise TD3RunError(str(exc)) from None
    if not bodies:
        raise TD3RunError("give at least one body (--body NAME or text form)")
    grids, texts = [], []
    for spec_text in bodies:
        try:
            g = B.resolve_body(str(spec_text))
        except B.InvalidBodyError as exc:
            raise TD3RunError(f"invalid body {spec_text!r}: {exc}") from None
        t = B.format_body(g)
        if t in texts:
            raise TD3RunError(f"body {spec_text!r} is given twice ({t}); give each body once")
        grids.append(g)
        texts.append(t)
    return spec, grids, texts


# ---------------------------------------------------------------------- checkpoints
def list_checkpoints(run: str | Path) -> list[tuple[int, Path]]:
    """(step, folder) of the run's complete checkpoints, oldest first."""
    return runs.list_checkpoints(Path(run) / CKPT_DIR, _CKPT, complete=_complete)


def _complete(p: Path) -> bool:
    return p.is_dir() and (p / "state.npz").is_file() and (p / "model.zip").is_file()


def _save_checkpoint(run: Path, model, env, meta: dict[str, Any], keep: int) -> Path:
    """Write a checkpoint folder under a temporary name, then rename it into place."""
    from morphdistill.rl.agent import buffer_arrays, rng_state

    step = int(model.num_timesteps)
    folder = run / CKPT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    final = folder / f"ckpt-{step:010d}"
    tmp = folder / f".tmp-ckpt-{step:010d}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        atomic_write_bytes(tmp / "model.zip", lambda f: model.save(f))
        rng_meta, rng_arrays = rng_state(model)
        env_state = env.state_dict()
        arrays = {**rng_arrays}
        arrays.update({f"buf_{k}": v for k, v in buffer_arrays(model.replay_buffer).items()})
        arrays["env_raw_obs"] = env_state.pop("raw_obs")
        for k in ("episode", "decision", "ep_return"):
            arrays[f"env_{k}"] = env_state.pop(k)
        sim = env_state.pop("sim", None) or {}
        arrays.update({f"sim_{k}": v for k, v in sim.items()})
        header = {
            "format": CKPT_FORMAT,
            "step": step,
            "run": meta,
            "rng": rng_meta,
            "env": env_state,
            "physics": sorted(sim),
        }
        blob = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        atomic_write_bytes(tmp / "state.npz", lambda f: np.savez(f, __meta__=blob, **arrays))
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    runs.prune_checkpoints(list_checkpoints(run), keep)
    return final


def _read_checkpoint(path: Path, env, device: str = "cpu") -> tuple[Any, dict, dict]:
    """(SB3 model on `device`, state.npz arrays, header) of a checkpoint folder; TD3RunError if
    unreadable."""
    import zipfile

    from stable_baselines3 import TD3

    try:
        with np.load(path / "state.npz", allow_pickle=False) as z:
            members = {k: z[k] for k in z.files}  # reads every member: CRC checked
        header = json.loads(bytes(members.pop("__meta__")).decode())
        if header.get("format") != CKPT_FORMAT:
            raise ValueError(f"format {header.get('format')!r}, expected {CKPT_FORMAT}")
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise TD3RunError(f"checkpoint {path} is truncated or corrupt ({exc})") from None
    try:
        model = TD3.load(path / "model.zip", env=env, device=device, force_reset=False)
    except Exception as exc:  # SB3 raises many kinds on a damaged archive (zip, pickle, torch)
        raise TD3RunError(
            f"checkpoint {path} is truncated or corrupt (model.zip: {type(exc).__name__}: {exc})"
        ) from None
    return model, members, header


def _restore(path: Path, env, model, members: dict, header: dict) -> bool:
    """Check a checkpoint's content and restore the replay buffer, the environments and the
    random generators from it; raises (any exception) when it does not fit the run. Returns
    whether the physics of the episodes in progress was restored."""
    from morphdistill.rl.agent import load_buffer_arrays, set_rng_state

    step = int(_CKPT.match(path.name).group(1))
    if header.get("step") != step or int(model.num_timesteps) != step:
        raise ValueError(
            f"holds step {header.get('step')!r} (model: {model.num_timesteps}), not {step}"
        )
    for name, tensor in model.policy.state_dict().items():
        if tensor.is_floating_point() and not bool(tensor.isfinite().all()):
            raise ValueError(f"model.zip tensor {name} holds NaN or infinite values")
    for name, a in members.items():  # the replay buffer and the observations in progress
        if name.startswith(("buf_", "env_")) and a.dtype.kind == "f" and not np.isfinite(a).all():
            raise ValueError(f"state.npz array {name} holds NaN or infinite values")
    load_buffer_arrays(
        model.replay_buffer,
        {k[4:]: v for k, v in members.items() if k.startswith("buf_")},
    )
    env_state = dict(header["env"])
    env_state["raw_obs"] = members["env_raw_obs"]
    for k in ("episode", "decision", "ep_return"):
        env_state[k] = members[f"env_{k}"]
    if header["physics"]:
        env_state["sim"] = {k: members[f"sim_{k}"] for k in header["physics"]}
    physics = env.load_state_dict(env_state)  # a rejected checkpoint's is overwritten by the next
    if not physics:
        # evogym: the episodes in progress cannot be restored; SB3 resets the env (new episodes).
        model._last_obs = None
    set_rng_state(model, header["rng"], members)
    return physics


def _load_checkpoint(run: Path, env, device: str = "cpu") -> tuple[Any, dict, bool, Path] | None:
    """(model, run meta, physics restored?, folder) of the newest good checkpoint, or None.

    One that does not load (a damaged model.zip or state.npz) or does not fit the run is named,
    renamed `*.corrupt` (kept) and the previous one is tried.
    """
    restored: dict[Path, bool] = {}

    def accept(read: tuple[Path, Any, dict, dict]) -> None:
        path, model, members, header = read
        restored[path] = _restore(path, env, model, members, header)

    try:
        found = load_newest_checkpoint(
            [p for _, p in list_checkpoints(run)],
            lambda path: (path, *_read_checkpoint(path, env, device)),
            error=TD3RunError,
            log=log,
            accept=accept,
        )
    except TD3RunError as exc:
        raise TD3RunError(
            f"{exc}. The unreadable files were renamed *.corrupt; run --resume again to start "
            "over from step 0"
        ) from None
    if found is None:
        return None
    (_, model, _, header), path = found
    return model, header["run"], restored[path], path


# ---------------------------------------------------------------------- evaluation
@contextmanager
def _rng_untouched():
    """Leave numpy's, Python's and torch's global generators (SB3's streams) as they were: an
    evaluation (or a first `n_params` call, which builds a torch model) must not shift training's
    random numbers, or a resumed run would differ from an uninterrupted one."""
    import random

    import torch

    np_state, py_state = np.random.get_state(), random.getstate()  # noqa: NPY002
    with torch.random.fork_rng(devices=[]):
        try:
            yield
        finally:
            np.random.set_state(np_state)  # noqa: NPY002
            random.setstate(py_state)


def _eval_rows(
    doc, cfg, model, env, bodies, step, n_updates, wall
) -> tuple[list[dict], np.ndarray]:
    """The rows of one evaluation (one per body) and the actor's Global FC parameters."""
    from morphdistill.evaluation import evaluate
    from morphdistill.rl.agent import actor_to_global_fc

    params = actor_to_global_fc(model.actor)
    train = env.pop_episode_stats()
    rows = []
    n = len(bodies)
    for b, body in enumerate(bodies):
        s = eval_seed(cfg.seed, step, b)
        res = evaluate(
            doc["task"],
            [body],
            params[None],
            repeats=cfg.eval_episodes,
            seed=s,
            backend=cfg.backend,
            max_decisions=cfg.max_decisions or None,
        )
        fit = float(res.fitness[0])
        rows.append(
            {
                "step": int(step),
                "body": doc["bodies"][b],
                "body_text": doc["body_texts"][b],
                "body_index": b,
                "body_steps": int(step) // n,
                "fitness": None if math.isnan(fit) else fit,
                "returns": [None if math.isnan(v) else float(v) for v in res.returns[0]],
                "error": res.errors[0],
                "eval_seed": s,
                "train_episodes": len(train[b]),
                "train_return": float(np.mean(train[b])) if train[b] else None,
                "gradient_steps": int(n_updates),
                "wall_time": round(float(wall), 3),
            }
        )
    return rows, params


def _write_actor(run: Path, doc: dict, params: np.ndarray, step: int) -> Path:
    from morphdistill.controllers import save_controller

    meta = {
        "source": "td3",
        "run": str(run),
        "task": doc["task"],
        "bodies": doc["bodies"],
        "step": int(step),
    }
    return save_controller(run / ACTOR_FILE, "global_fc", params, meta)


def _plot(run: Path) -> None:
    try:
        from morphdistill.rl.plots import plot_td3_curves

        plot_td3_curves([run], run / CURVES_FILE)
    except Exception as exc:  # a figure must never stop training; say so in the log
        log.warning("could not draw %s: %s", run / CURVES_FILE, exc)


# ---------------------------------------------------------------------- the loop
def _set_numba_threads(n: int | None) -> int | None:
    """Set numba's thread count (if numba is installed); returns the previous one."""
    if n is None:
        return None
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency
        return None
    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    return before


def _train(run: Path, doc: dict, cfg: TD3Config, *, resume: bool, progress: bool) -> TD3Result:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    from morphdistill import bodies as B
    from morphdistill.rl.agent import build_model
    from morphdistill.rl.env import BodiesVecEnv

    bodies = [B.parse_body(t) for t in doc["body_texts"]]
    n = len(bodies)
    cfg = cfg.for_bodies(n)  # from here on, counts are transitions over all bodies together
    threads_before = torch.get_num_threads()
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    # The engine on one thread: a batch of a few bodies gains nothing from more, and numba's
    # OpenMP threads spin after every call, taking the core torch trains on (the smoke run used
    # 2.7x the CPU time with the default 2 threads here). Results do not depend on it.
    numba_before = _set_numba_threads(1)
    env = BodiesVecEnv(
        doc["task"],
        bodies,
        seed=env_seed(cfg.seed),
        backend=cfg.backend,
        max_decisions=cfg.max_decisions or None,
    )
    try:
        found = _load_checkpoint(run, env, resolve_device(cfg.device)) if resume else None
        metrics = run / METRICS_FILE
        if found is not None:
            model, meta, physics, path = found
            step0 = int(model.num_timesteps)
            wall0, n_evals = float(meta["wall_time"]), int(meta["n_evals"])
            runs.truncate_metrics(metrics, "step", step0)
            log.info(
                "resumed from %s (step %d%s)",
                path.name,
                step0,
                "" if physics else "; episodes in progress restarted: the evogym backend",
            )
        else:
            model = build_model(env, cfg)
            wall0, n_evals = 0.0, 0
            atomic_write_text(metrics, "")
            (run / ACTOR_FILE).unlink(missing_ok=True)
        start = time.monotonic()
        schedule = eval_steps(cfg, n)
        points = [s for s in schedule if s > model.num_timesteps or (s == 0 and n_evals == 0)]
        final = schedule[-1]

        class _Bar(BaseCallback):
            def _on_step(self) -> bool:
                bar.update(n)
                return True

        bar = tqdm(
            total=final,
            initial=int(model.num_timesteps),
            unit="step",
            desc=f"td3 {run.name}",
            disable=not progress,
            file=sys.stderr,
            dynamic_ncols=True,
        )
        last_rows: list[dict] = [r for r in read_jsonl(metrics)][-n:]
        try:
            for target in points:
                if target > model.num_timesteps:
                    model.learn(
                        total_timesteps=target - model.num_timesteps,
                        reset_num_timesteps=False,
                        callback=_Bar(),
                        log_interval=None,
                    )
                step = int(model.num_timesteps)
                wall = wall0 + time.monotonic() - start
                with _rng_untouched():
                    rows, params = _eval_rows(
                        doc, cfg, model, env, bodies, step, model._n_updates, wall
                    )
                    append_metrics(metrics, rows, fsync=True)
                    _write_actor(run, doc, params, step)
                last_rows = rows
                n_evals += 1
                log.info(
                    "step %d: %s",
                    step,
                    ", ".join(f"{r['body']} {r['fitness']}" for r in rows),
                )
                if step > 0 and (n_evals % cfg.checkpoint_every == 0 or step >= final):
                    with _rng_untouched():
                        _save_checkpoint(
                            run,
                            model,
                            env,
                            {"wall_time": wall, "n_evals": n_evals},
                            cfg.keep_checkpoints,
                        )
                        _plot(run)
        finally:
            bar.close()
    finally:
        env.close()
        torch.set_num_threads(threads_before)
        _set_numba_threads(numba_before)
    fitness = {r["body"]: r["fitness"] for r in last_rows}
    return TD3Result(run, int(model.num_timesteps), fitness, run / ACTOR_FILE)


# Bytes of one replay-buffer transition: observation and next observation (201 float32 each), 25
# float32 actions, reward and done (SB3's ReplayBuffer without memory optimisation).
TRANSITION_BYTES = (2 * 201 + 25 + 2) * 4


def check_buffer_memory(cfg: TD3Config) -> None:
    """Raise TD3RunError if the replay buffer SB3 preallocates would not fit in memory."""
    from morphdistill.validation import check_memory

    check_memory(
        TD3RunError,
        f"the replay buffer ({cfg.buffer_size:,} transitions)",
        cfg.buffer_size * TRANSITION_BYTES,
        "lower buffer_size in the config",
    )


def run_td3(
    out: str | Path,
    task: str,
    bodies: Sequence[str],
    cfg: TD3Config,
    *,
    progress: bool = False,
) -> TD3Result:
    """Create run folder `out` and train one TD3 policy on all `bodies` at once.

    Args:
        out: the new run folder (absent or empty).
        task: task id (`walker`, `bridgewalker`).
        bodies: body names or text forms; one body = isolated training.
        cfg: the resolved config.
        progress: show a tqdm progress bar on stderr.

    Raises:
        TD3RunError: `out` already holds a run, a bad task or body, or SB3 is missing. Nothing is
            written then.
    """
    _require_sb3()
    spec, _, texts = _resolve(task, bodies)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise TD3RunError(f"--out {out}: expected a folder; it is a file")
    if (out / CONFIG_FILE).exists():
        raise TD3RunError(f"{out} already holds a run; continue it with --resume {out}")
    if out.is_dir() and any(p.name != ".lock" for p in out.iterdir()):
        raise TD3RunError(f"--out {out}: expected a new or empty folder; it holds other files")
    check_buffer_memory(cfg)
    resolve_device(cfg.device, TD3RunError)
    out.mkdir(parents=True, exist_ok=True)
    with run_lock(out):
        if (out / CONFIG_FILE).exists():
            raise TD3RunError(f"{out} already holds a run; continue it with --resume {out}")
        doc = {
            "kind": KIND,
            "task": spec.task_id,
            "bodies": [str(b).strip() for b in bodies],
            "body_texts": texts,
            "config": config_to_dict(cfg),
            "versions": versions("td3"),
        }
        write_config(out, doc)
        with run_log(out, log):
            log.info("new run: %s on %s", spec.task_id, ", ".join(doc["bodies"]))
            return _train(out, doc, cfg, resume=False, progress=progress)


def resume_td3(run: str | Path, *, steps: int | None = None, progress: bool = False) -> TD3Result:
    """Continue a run from its newest checkpoint (no checkpoint: from the start) with its own
    config; `steps` raises the run's total (never below its newest checkpoint)."""
    _require_sb3()
    run = Path(run)
    doc, cfg = read_run(run)
    check_buffer_memory(cfg)
    resolve_device(cfg.device, TD3RunError)
    with run_lock(run):
        if steps is not None and steps != cfg.steps:
            done = max((s for s, _ in list_checkpoints(run)), default=0)
            k = len(doc["body_texts"]) if cfg.budget == "per_body" else 1
            if steps * k < done:
                per = " per body" if k > 1 else ""
                raise TD3RunError(
                    f"--steps {steps}{per} is below the run's newest checkpoint (step {done} over "
                    f"all bodies); a run cannot shrink"
                )
            try:
                cfg = replace(cfg, steps=steps)
            except TD3ConfigError as exc:
                raise TD3RunError(str(exc)) from None
            doc["config"] = config_to_dict(cfg)
            write_config(run, doc)
        with run_log(run, log):
            return _train(run, doc, cfg, resume=True, progress=progress)
