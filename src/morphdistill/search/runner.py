"""The run loop shared by `explore` (MAP-Elites) and `evolve` (AFPO): run folder, metrics,
checkpoints, resume, progress, Ctrl-C.

A run folder holds::

    RUN/config.json        resolved config, run kind, package versions
    RUN/metrics.jsonl      one JSON object per completed generation
    RUN/log.txt            the run's log (appended across resumes)
    RUN/checkpoints/       ckpt-GGGGGGGG.npz, the newest `keep_checkpoints`
    RUN/map.png, RUN/fitness.png   written at the end (and by `archive plot`)

Randomness: the searcher's generator is seeded with SeedSequence(seed, spawn_key=(0,)); the
evaluation noise of generation g with SeedSequence(seed, spawn_key=(1, g)). Both are independent of
the executor, so a resumed run is bit-for-bit the uninterrupted one.
"""

from __future__ import annotations

import logging
import math
import signal
import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.evaluation.executors import ExecutorError
from morphdistill.runs import (
    append_metrics,
    run_lock,
    run_log,
    truncate_metrics,
    versions,
    warn_if_other_machine,
    write_config,
)
from morphdistill.search.checkpoint import (
    CheckpointError,
    check_search_state,
    load_latest,
    save_checkpoint,
)
from morphdistill.search.config import (
    ConfigError,
    EvolveConfig,
    ExploreConfig,
    config_to_dict,
)

# the run folder's names, error and config reader live in `runfolder` (no circle through the
# plots and archive views, which read run folders too); re-exported here
from morphdistill.search.runfolder import (
    CKPT_DIR,
    CONFIG_FILE,
    METRICS_FILE,
    RunError,
    read_run_config,
)

log = logging.getLogger("morphdistill.search")

SEARCH_KEY, EVAL_KEY = 0, 1

EvaluateFn = Callable[..., Any]


@dataclass
class RunResult:
    """What `run_search` leaves behind."""

    run: Path
    generation: int
    searcher: Any
    interrupted: bool = False


def searcher_seed(seed: int) -> np.random.SeedSequence:
    """The searcher's own stream."""
    return np.random.SeedSequence(int(seed), spawn_key=(SEARCH_KEY,))


def eval_seed(seed: int, generation: int) -> np.random.SeedSequence:
    """The evaluation noise of one generation."""
    return np.random.SeedSequence(int(seed), spawn_key=(EVAL_KEY, int(generation)))


def _validate(kind: str, cfg: Any) -> None:
    from morphdistill.sim import UnknownTaskError, get_task

    try:
        get_task(cfg.task)
    except UnknownTaskError as exc:
        raise RunError(str(exc)) from None
    _make_searcher(kind, cfg)


def _make_searcher(kind: str, cfg: Any) -> Any:
    """The searcher of run kind `kind` from its config (both ask and tell in one shape:
    `ask_items` / `tell_items`, so the run loop does not depend on the kind)."""
    return _SEARCHERS[kind](cfg)


def _map_elites(cfg: Any) -> Any:
    from morphdistill.search.map_elites import MapElites, MapElitesParams

    return MapElites(
        MapElitesParams(
            batch_size=cfg.batch_size,
            n_random=cfg.n_random,
            body_mutation_prob=cfg.body_mutation_prob,
            sigma=cfg.sigma,
            voxel_mutation_rate=cfg.voxel_mutation_rate,
            controller=cfg.controller,
        ),
        seed=searcher_seed(cfg.seed),
    )


def _afpo(cfg: Any) -> Any:
    from morphdistill.bodies import InvalidBodyError, resolve_body
    from morphdistill.search.afpo import Afpo, AfpoParams

    try:
        bodies = np.stack([resolve_body(b, min_actuators=1) for b in cfg.bodies])
    except InvalidBodyError as exc:
        raise RunError(f"invalid body: {exc}") from None
    start = None
    if cfg.init_params:
        from morphdistill.controllers import ControllerFileError, load_controller

        try:
            ckind, start, _ = load_controller(cfg.init_params)
        except ControllerFileError as exc:
            raise RunError(str(exc)) from None
        if ckind != cfg.controller:
            raise RunError(
                f"{cfg.init_params} holds a {ckind} controller; this run evolves {cfg.controller}"
            )
    return Afpo(
        AfpoParams(
            population=cfg.population,
            n_random=cfg.n_random,
            sigma=cfg.sigma,
            controller=cfg.controller,
        ),
        seed=searcher_seed(cfg.seed),
        fixed_bodies=bodies,
        start_params=start,
        joint=cfg.joint,
    )


# run kind -> its searcher from the run's config
_SEARCHERS = {"explore": _map_elites, "evolve": _afpo}


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return _clean(float(v))
    return v


class _StopSignals:
    """Ctrl-C (SIGINT) and SIGTERM (e.g. a cluster's pre-emption) stop the run cleanly.

    During an evaluation they raise KeyboardInterrupt at once (the generation in flight is
    dropped). Inside `critical()` (tell, metrics line, checkpoint) they are held until the block
    ends, so a generation is never half recorded.
    """

    def __init__(self) -> None:
        self.requested = False
        self._critical = False
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        self.requested = True
        if not self._critical:
            raise KeyboardInterrupt

    def __enter__(self) -> _StopSignals:
        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        except ValueError:  # not the main thread: keep Python's defaults
            pass
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)

    @contextmanager
    def critical(self):
        self._critical = True
        try:
            yield
        finally:
            self._critical = False
        if self.requested:
            raise KeyboardInterrupt


def run_search(
    kind: str,
    run: str | Path,
    config: ExploreConfig | EvolveConfig | None = None,
    *,
    resume: bool = False,
    generations: int | None = None,
    executor: Any = "serial",
    workers: int | None = None,
    address: str | None = None,
    evaluate_fn: EvaluateFn | None = None,
    progress: bool | None = None,
    stop_after: int | None = None,
    plots: bool = True,
    connect_timeout: float | None = None,
) -> RunResult:
    """Run (or continue) a search in the folder `run`.

    Args:
        kind: "explore" (MAP-Elites) or "evolve" (AFPO).
        run: the run folder; must not hold a run unless `resume`.
        config: the run's config (ignored with `resume`: the folder's own is used).
        resume: continue from the newest readable checkpoint (a fresh start if there is none).
        generations: with `resume`, a new total number of generations (to extend a run).
        executor, workers, address: where evaluations run: a name (`make_executor`), or an
            open executor, used and left open (one pool for many runs).
        evaluate_fn: stands in for `morphdistill.evaluation.evaluate` (tests).
        progress: show a progress bar; None shows one when stderr is a terminal.
        stop_after: stop (with a checkpoint) once this many generations are done in total.
        plots: write the map and fitness PNGs at the end.
        connect_timeout: seconds to reach a Dask scheduler (`make_executor`).

    The run folder is locked (`RUN/.lock`, `morphdistill.runs.run_lock`) while the run
    writes into it; a second writer gets a RunLockedError naming the holder's pid.
    """
    run = Path(run)
    if run.exists() and not run.is_dir():
        raise RunError(f"{run} is a file; a run folder was expected")
    if resume:
        kind_found, config = read_run_config(run)
        if kind_found != kind:
            raise RunError(
                f"{run} is a `{kind_found}` run; resume it with "
                f"`morphdistill {kind_found} --resume`"
            )
        if generations is not None and generations != config.generations:
            import dataclasses

            try:
                config = dataclasses.replace(config, generations=generations)
            except ConfigError as exc:
                raise RunError(str(exc)) from None
    else:
        if config is None:
            raise ValueError("config is required for a new run")
        if (run / CONFIG_FILE).exists():
            raise RunError(
                f"{run} already holds a run; continue it with --resume or pick a new --out"
            )
        if run.exists() and any(run.iterdir()):
            raise RunError(f"{run} exists and is not empty; pick a new --out")
        _validate(kind, config)  # before anything is written
    ex, owned = None, False
    try:
        if not resume:  # an unreachable Dask scheduler fails before anything is written
            ex, owned = _open_executor(executor, workers, address, connect_timeout)
            run.mkdir(parents=True, exist_ok=True)
        with run_lock(run):
            if not resume:
                if (run / CONFIG_FILE).exists():  # another `--out` of this folder came first
                    raise RunError(f"{run} already holds a run; continue it with --resume")
                _write_config(run, kind, config)
            else:
                ex, owned = _open_executor(executor, workers, address, connect_timeout)
            with run_log(run, log):
                if resume:
                    warn_if_other_machine(run, log)
                return _loop(
                    kind, run, config, resume, ex, evaluate_fn, progress, stop_after, plots
                )
    finally:
        if owned:
            ex.close()


def _open_executor(spec: Any, workers: Any, address: Any, connect_timeout: Any) -> Any:
    """(executor or None for serial, whether this run closes it)."""
    if spec == "serial":
        return None, False
    from morphdistill.evaluation.executors import open_executor

    return open_executor(spec, workers, address, connect_timeout)


BEST_CONTROLLER = "best_controller.npz"


def _save_best(run: Path, cfg: Any, searcher: Any) -> None:
    """AFPO: the population's fittest controller as a controller file (for finetuning, distill)."""
    from morphdistill.controllers import save_controller

    _, params, fitness = searcher.best()
    try:
        save_controller(
            run / BEST_CONTROLLER,
            cfg.controller,
            params,
            {
                "fitness": fitness,
                "bodies": list(cfg.bodies),
                "joint": cfg.joint,
                "task": cfg.task,
                "generation": searcher.generation,
            },
        )
    except ValueError as exc:  # e.g. a test's fake controller of another size
        log.warning("could not save %s: %s", BEST_CONTROLLER, exc)


def _write_config(run: Path, kind: str, config: Any) -> None:
    doc = {
        "kind": kind,
        "config": config_to_dict(config),
        "seed": config.seed,
        "versions": versions("search"),
    }
    write_config(run, doc)


def _loop(
    kind,
    run,
    cfg,
    resume,
    ex,
    evaluate_fn,
    progress,
    stop_after,
    plots,
) -> RunResult:
    from morphdistill.sim import get_task

    task = get_task(cfg.task)
    searcher = _make_searcher(kind, cfg)
    wall0, env_steps = 0.0, 0
    if resume:
        # temp files of a checkpoint write that was killed half-way: never complete, safe to drop
        for stale in (run / CKPT_DIR).glob(".ckpt-*.tmp-*") if (run / CKPT_DIR).is_dir() else []:
            log.info("removing %s (an interrupted checkpoint write)", stale.name)
            stale.unlink()

        def fits(state: dict[str, Any]) -> None:
            # A checkpoint that reads but does not fit this run (shapes, kinds, counts) is
            # treated like a corrupt one: renamed *.corrupt, named, the previous one tried.
            trial = _make_searcher(kind, cfg)
            check_search_state(state, kind, trial.n_params, len(getattr(cfg, "bodies", ())) or 1)
            trial.load_state_dict(state)
            trial.stats()

        try:
            found = load_latest(run / CKPT_DIR, accept=fits)
        except CheckpointError as exc:
            raise RunError(
                f"{exc}. The unreadable files were renamed *.corrupt; run --resume again to start "
                "over from generation 0"
            ) from None
        if found is None:
            log.info("resume: no checkpoint in %s; starting from generation 0", run / CKPT_DIR)
        else:
            state, meta, path = found
            searcher.load_state_dict(state)
            if searcher.generation > cfg.generations:
                raise RunError(
                    f"{run} has already run {searcher.generation} generations; "
                    f"--generations {cfg.generations} would end before that"
                )
            wall0, env_steps = float(meta.get("wall_time", 0.0)), int(meta.get("env_steps", 0))
            log.info("resumed from %s (generation %d)", path, searcher.generation)
        if cfg != read_run_config(run)[1]:  # --generations extended the run
            _write_config(run, kind, cfg)
            log.info("generations set to %d", cfg.generations)
        dropped = truncate_metrics(run / METRICS_FILE, "generation", searcher.generation)
        if dropped:
            log.info("dropped %d metrics line(s) after generation %d", dropped, searcher.generation)
    else:
        log.info("new %s run in %s: %s", kind, run, config_to_dict(cfg))

    if evaluate_fn is None:
        from morphdistill.evaluation import evaluate as evaluate_fn
    end = cfg.generations if stop_after is None else min(cfg.generations, stop_after)
    start_gen = searcher.generation
    show = sys.stderr.isatty() if progress is None else progress
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(
            total=cfg.generations, initial=start_gen, unit="gen", desc=kind, dynamic_ncols=True
        )
    t0 = time.monotonic()
    last_ckpt = start_gen
    interrupted = False

    def checkpoint() -> None:
        nonlocal last_ckpt
        meta = {"wall_time": wall0 + time.monotonic() - t0, "env_steps": env_steps}
        path = save_checkpoint(run / CKPT_DIR, searcher.state_dict(), meta, cfg.keep_checkpoints)
        last_ckpt = searcher.generation
        log.info("checkpoint %s", path.name)

    max_dec = cfg.max_decisions or None
    try:
        with _StopSignals() as stop:
            while searcher.generation < end:
                gen = searcher.generation + 1
                bodies, params = searcher.ask_items()
                res = evaluate_fn(
                    task,
                    bodies,
                    params,
                    kind=cfg.controller,
                    repeats=cfg.repeats,
                    seed=eval_seed(cfg.seed, gen),
                    executor=ex,
                    backend=cfg.backend,
                    max_decisions=max_dec,
                )
                if stop.requested:  # workers may have seen the Ctrl-C first: drop this generation
                    raise KeyboardInterrupt
                fit = np.asarray(res.fitness, dtype=np.float64)
                for e in sorted({e for e in res.errors if e}):
                    log.warning("generation %d: evaluation failed: %s", gen, e)
                # tell + metrics line + checkpoint happen together or not at all
                with stop.critical():
                    env_steps += int(res.env_steps)
                    info = searcher.tell_items(fit)
                    rec = {
                        "generation": gen,
                        "evaluations": searcher.n_evaluations,
                        "env_steps": env_steps,
                        **info,
                        **searcher.stats(),
                        "wall_time": round(wall0 + time.monotonic() - t0, 3),
                    }
                    append_metrics(run / METRICS_FILE, [{k: _clean(v) for k, v in rec.items()}])
                    if gen % cfg.checkpoint_every == 0 or gen == end:
                        checkpoint()
                if bar is not None:
                    bar.update(1)
                    post = {"best": f"{rec['max_fitness']:.3f}"}
                    if "filled" in rec:
                        post["cells"] = rec["filled"]
                    bar.set_postfix(post, refresh=False)
    except KeyboardInterrupt:
        interrupted = True
        log.warning("interrupted after generation %d", searcher.generation)
        if searcher.generation != last_ckpt:
            checkpoint()
    except ExecutorError as exc:  # e.g. the Dask scheduler went away: keep what is done
        log.error("%s", exc)
        if searcher.generation != last_ckpt:
            checkpoint()
        raise RunError(
            f"{exc}; {run} is kept at generation {searcher.generation}: continue it with "
            f"`morphdistill {kind} --resume {run}`"
        ) from None
    finally:
        if bar is not None:
            bar.close()
    if not interrupted and searcher.generation >= cfg.generations:
        log.info("finished: %d generations", searcher.generation)
        if hasattr(searcher, "best"):  # a searcher with one champion (AFPO): RUN/best.npz
            _save_best(run, cfg, searcher)
        if plots:
            try:
                from morphdistill.search.plots import plot_run

                plot_run(run)
            except Exception as exc:  # a plot must never lose a finished run
                log.error("plots failed: %s", exc)
    if interrupted:
        raise KeyboardInterrupt
    return RunResult(run, searcher.generation, searcher, interrupted)
