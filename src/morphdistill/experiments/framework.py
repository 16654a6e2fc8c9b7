"""One way for a study to be a run: folder, resolved config, named stages done once, resume.

A study (or `reproduce`, several studies) is a list of named `Stage`s run in order in one folder::

    RUN/config.json     kind ("study" or "reproduce"), studies, preset, task, seed, the resolved
                        settings (presets/studies.toml), executor, package versions
    RUN/stages.jsonl    one line per finished stage: stage, elapsed_s, finished, result
    RUN/map/            the shared explore run; RUN/students/<name>/ the shared distill runs
    RUN/<study>/        study.json, figures/, tables/, stats.json, commands.txt (a single
                        `morphdistill study NAME --out S` writes these directly in S)

A stage listed in stages.jsonl is never run again; one that was cut off (SIGKILL, Ctrl-C) is run
again from the top, and every stage is written so that this gives what an uninterrupted run gives:
explore / evolve / distill runs resume from their own checkpoints (bit for bit), everything else
is a deterministic function of finished stages, written atomically. Stages with the same name from
different studies (the map, a student two studies share) run once. Each study ends with a stage
`<study>/study` that writes its figures, tables, stats.json, commands.txt and, last, study.json.

Each stage names the stages it reads (`Stage.needs`): the stages form a graph, checked before a
run starts (`stage_order`), that says which stages may run at the same time (`reproduce --plan
--workers N` projects that). The serial run goes in the studies' own order, which follows it;
with `parallel_stages` (`--executor dask --parallel-stages`) every stage is a task on a Dask
worker, started once the stages it needs are done, and the driver only schedules and records.
A long stage may be split into shares (`Stage.part_of`: shards that the whole needs, such as a
finetuning task's bodies); a run that finished the whole before the split resumes as it is.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import heapq
import importlib
import json
import os
import shutil
import statistics
import sys
import time
import tomllib
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from morphdistill.errors import MorphdistillError, UsageError
from morphdistill.fileio import atomic_write_text
from morphdistill.names import STUDY_PRESETS
from morphdistill.runs import CONFIG_FILE, STAGES_FILE, STUDY_FILE, run_lock, versions, write_config

STATS_FILE = "stats.json"
COMMANDS_FILE = "commands.txt"
PRESETS = STUDY_PRESETS
STAGE_OVERHEAD = 2.0  # cost units (about CPU seconds) every stage pays: imports, files, pools
GPU_RESOURCE = "GPU"  # the Dask worker resource a training stage asks for with --device cuda


class StudyError(MorphdistillError, ValueError):
    """A study run that cannot be created or resumed; the message says what to do."""


@dataclass(frozen=True)
class Stage:
    """One named piece of work of a study.

    Attributes:
        name: unique within a run folder; stages of the same name (from several studies) run once.
        run: does the work, `run(ctx)`; must be restartable after a kill (see the module docstring).
            Its JSON-able return value is kept in stages.jsonl (`Context.result`).
        cost: relative cost (about CPU seconds: benchmarks/study_costs.py) for the estimate of
            the time left.
        commands: the equivalent `morphdistill ...` command lines, for commands.txt.
        needs: names of the stages whose results (`Context.result`) or folders (the map, a
            student, a study's data) this one reads; it runs only after they finished. Stages
            that need nothing of each other may run at the same time (`stage_order`).
        part_of: the stage whose work this one does a share of (a shard), which needs it; ""
            for none. A run folder whose `part_of` stage finished before its work was split
            holds no record of the shares: the whole's record covers them (`run_studies`), and
            study.json lists the whole only.
        trains: it trains a network (a student, TD3) on the run's `--device`: with `cuda` and
            parallel stages it runs only on a Dask worker that declares the resource
            `GPU_RESOURCE` (`dask worker --resources GPU=1`); every other stage runs anywhere.
    """

    name: str
    run: Callable[[Context], Any]
    cost: float = 1.0
    commands: tuple[str, ...] = ()
    needs: tuple[str, ...] = ()
    part_of: str = ""
    trains: bool = False


def stage_order(needs: Mapping[str, Sequence[str]]) -> list[str]:
    """A topological order of a stage graph: every stage after the stages it needs.

    Among the stages whose needs have finished the earliest in `needs`' own order goes first, so
    an order that already puts every stage after its needs (a study's serial order) comes back
    unchanged. Pure: looks at names only.

    Args:
        needs: stage name -> the names it needs, in the serial order of the stages.

    Returns:
        The stage names, len(needs) of them.

    Raises:
        StudyError: a need that names no stage, or a cycle (the message names its stages).
    """
    index = {name: i for i, name in enumerate(needs)}
    for name, want in needs.items():
        unknown = [w for w in want if w not in index]
        if unknown:
            raise StudyError(
                f"stage {name!r} needs {', '.join(map(repr, unknown))}, which is no stage of this "
                f"run; a stage can only need stages that its study (or an earlier one) lists"
            )
    waiting = {name: len(set(want)) for name, want in needs.items()}
    users: dict[str, list[str]] = {name: [] for name in needs}
    for name, want in needs.items():
        for w in set(want):
            users[w].append(name)
    ready = [index[name] for name, k in waiting.items() if k == 0]
    heapq.heapify(ready)
    names = list(needs)
    out: list[str] = []
    while ready:
        name = names[heapq.heappop(ready)]
        out.append(name)
        for u in users[name]:
            waiting[u] -= 1
            if waiting[u] == 0:
                heapq.heappush(ready, index[u])
    if len(out) < len(names):
        raise StudyError(f"the stages form a cycle: {' -> '.join(_cycle(needs, set(out)))}")
    return out


def _cycle(needs: Mapping[str, Sequence[str]], placed: set[str]) -> list[str]:
    """One cycle among the stages not in `placed` (each of those needs another such stage), as
    a path that ends where it starts."""
    name = next(n for n in needs if n not in placed)
    path: list[str] = []
    while name not in path:
        path.append(name)
        name = next(w for w in needs[name] if w not in placed)
    return [*path[path.index(name) :], name]


def remaining_path(
    costs: Mapping[str, float], needs: Mapping[str, Sequence[str]]
) -> dict[str, float]:
    """Stage -> the longest path from its start to the end of the run, its own cost included:
    of the stages ready at once, the one with the longest is best started first (parallel
    stages, `plan.schedule`).

    Raises:
        StudyError: an unknown need or a cycle (`stage_order`).
    """
    users: dict[str, list[str]] = {n: [] for n in needs}
    for n, want in needs.items():
        for w in dict.fromkeys(want):
            users[w].append(n)
    tail: dict[str, float] = {}
    for n in reversed(stage_order(needs)):
        tail[n] = float(costs[n]) + max((tail[u] for u in users[n]), default=0.0)
    return tail


def order_stages(stages: Sequence[Stage]) -> list[Stage]:
    """`stages` in `stage_order` (unchanged where each already follows its needs).

    Raises:
        StudyError: two stages with one name, an unknown need, a cycle.
    """
    by_name: dict[str, Stage] = {}
    for s in stages:
        if s.name in by_name:
            raise StudyError(f"two stages are named {s.name!r}; stage names must be unique")
        by_name[s.name] = s
    return [by_name[n] for n in stage_order({s.name: s.needs for s in stages})]


REMEDY_SECTIONS = ("unseen", "scaling")  # the studies that take [<preset>.<study>.remedies]


def with_remedies(
    settings: dict[str, dict[str, Any]], remedies: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """`settings` with each named distillation recipe added as a remedy (`{"recipe": NAME}`) of
    the studies in `REMEDY_SECTIONS`; a remedy the preset has already is kept as it is."""
    from morphdistill.distill.config import recipes

    known = recipes()
    if "paper" in remedies:
        raise StudyError("--remedies: paper is the recipe the studies' own students have already")
    bad = [r for r in remedies if r not in known]
    if bad:
        names = ", ".join(r for r in known if r != "paper")
        raise StudyError(f"--remedies: unknown recipe(s) {', '.join(bad)}; known: {names}")
    out = {k: dict(v) for k, v in settings.items()}
    for section in REMEDY_SECTIONS:
        if not remedies:
            break
        table = dict(out.get(section, {}))
        table["remedies"] = {**{r: {"recipe": r} for r in remedies}, **table.get("remedies", {})}
        out[section] = table
    return out


def load_settings(preset: str) -> dict[str, dict[str, Any]]:
    """The tables `[preset.*]` of the packaged presets/studies.toml."""
    if preset not in PRESETS:
        raise StudyError(f"--preset must be one of {', '.join(PRESETS)}; got {preset!r}")
    text = (resources.files("morphdistill") / "presets" / "studies.toml").read_text()
    return {k: dict(v) for k, v in tomllib.loads(text).get(preset, {}).items()}


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _fmt_s(s: float) -> str:
    s = max(0.0, float(s))
    if s < 60:
        return f"{s:.1f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


@dataclass
class Context:
    """What a stage sees: the run folder, the preset's settings, the executor, earlier results."""

    root: Path
    kind: str
    studies: tuple[str, ...]
    preset: str
    task: str
    seed: int
    all_settings: dict[str, dict[str, Any]]
    executor_kw: dict[str, Any] = field(default_factory=dict)
    results: dict[str, Any] = field(default_factory=dict)
    external_map: Path | None = None  # an existing explore run used read-only instead of RUN/map
    device: str = "cpu"  # where students and TD3 train (names.DEVICES; the run's --device)
    # what the cost plan has counted: teachers whose recordings a planned stage already pays for
    # (per recording settings), and the map's cells (experiments.plan)
    recorded: dict[str, int] = field(default_factory=dict)
    planned_cells: int | None = None
    # the run's open evaluation pool (`shared_pool`): every stage's runs use it, so a process
    # pool starts once per run instead of once per AFPO run or student
    pool: Any = field(default=None, repr=False, compare=False)

    # -- places ---------------------------------------------------------------------------------
    def study_dir(self, name: str) -> Path:
        """RUN/<name> in a reproduce run, RUN itself for a single study."""
        return self.root if self.kind == "study" else self.root / name

    @property
    def map_dir(self) -> Path:
        return self.external_map if self.external_map is not None else self.root / "map"

    def student_dir(self, name: str) -> Path:
        return self.root / "students" / name

    def rel(self, path: Path) -> str:
        """`path` as `RUN/...` (for commands.txt and study.json: independent of where RUN is)."""
        if self.external_map is not None and Path(path) == self.external_map:
            return str(path)
        try:
            return str(Path("RUN") / Path(path).relative_to(self.root))
        except ValueError:
            return str(path)

    # -- settings and results -------------------------------------------------------------------
    def settings(self, section: str) -> dict[str, Any]:
        """A table of presets/studies.toml for this preset (a copy; empty if absent)."""
        return dict(self.all_settings.get(section, {}))

    def result(self, stage: str) -> Any:
        """The value a finished stage returned."""
        if stage not in self.results:
            raise KeyError(f"stage {stage!r} has not finished (finished: {sorted(self.results)})")
        return self.results[stage]

    @contextlib.contextmanager
    def shared_pool(self) -> Iterator[None]:
        """Hold one evaluation executor open in `pool` for the stages run inside (closed after)."""
        if self.pool is not None or self.executor_kw.get("executor", "serial") == "serial":
            yield
            return
        with self._new_executor() as ex:
            self.pool = ex
            try:
                yield
            finally:
                self.pool = None

    def search_executor(self) -> dict[str, Any]:
        """`run_search` / `run_distill` keywords: the shared pool if one is open, else names."""
        if self.pool is not None:
            return {"executor": self.pool}
        ex = {k: self.executor_kw.get(k) for k in ("workers", "address")}
        ex["executor"] = self.executor_kw.get("executor", "serial")
        return ex

    @contextlib.contextmanager
    def executor(self) -> Iterator[Any]:
        """An evaluation executor for `evaluate(..., executor=...)`: the shared pool when one is
        open, else a new one closed afterwards."""
        if self.pool is not None:
            yield self.pool
            return
        with self._new_executor() as ex:
            yield ex

    @contextlib.contextmanager
    def _new_executor(self) -> Iterator[Any]:
        from morphdistill.evaluation import make_executor

        extra = {}
        if self.executor_kw.get("connect_timeout") is not None:
            extra["connect_timeout"] = self.executor_kw["connect_timeout"]
        ex = make_executor(
            self.executor_kw.get("executor", "serial"),
            workers=self.executor_kw.get("workers"),
            address=self.executor_kw.get("address"),
            **extra,
        )
        try:
            yield ex
        finally:
            ex.close()

    # -- runs of the other stages (new, or resumed where a killed stage left one) ---------------
    def _fresh(self, folder: Path) -> bool:
        """True if `folder` must be (re)created: no run config in it. A folder without config.json
        was left by a kill before the run wrote its config: it is ours, so it is removed."""
        if (folder / CONFIG_FILE).is_file():
            return False
        if folder.exists():
            shutil.rmtree(folder)
        return True

    def explore(self, folder: Path, overrides: dict[str, Any]) -> Path:
        """A MAP-Elites run in `folder` (preset paper + overrides), new or resumed."""
        return self._search("explore", folder, overrides)

    def evolve(self, folder: Path, overrides: dict[str, Any]) -> Path:
        """An AFPO run in `folder` (preset paper + overrides), new or resumed."""
        return self._search("evolve", folder, overrides)

    def _search(self, kind: str, folder: Path, overrides: dict[str, Any]) -> Path:
        from morphdistill.configs import load_config
        from morphdistill.search.config import EvolveConfig, ExploreConfig
        from morphdistill.search.runner import run_search

        folder = Path(folder)
        ex = self.search_executor()
        if self.pool is None:
            ex["connect_timeout"] = self.executor_kw.get("connect_timeout")
        if self._fresh(folder):
            cls = ExploreConfig if kind == "explore" else EvolveConfig
            cfg = load_config(cls, "paper", None, {"task": self.task, **overrides})
            run_search(kind, folder, cfg, progress=False, **ex)
        else:
            run_search(kind, folder, resume=True, progress=False, **ex)
        return folder

    def distill(
        self,
        folder: Path,
        map_run: Path | list[Path],
        overrides: dict[str, Any],
        recordings: Path | None = None,
    ) -> dict[str, Any]:
        """A distill run in `folder` (preset paper + overrides), new or resumed, then assessed.

        `map_run` is a map (explore run) or a list of runs (evolve runs: their champions teach);
        `recordings` a shared store of teacher recordings (`distill.recordings`).
        Returns the assessment document (also in `folder/assessment.json`).
        """
        from morphdistill.configs import load_config
        from morphdistill.distill.assess import assess
        from morphdistill.distill.config import DistillConfig
        from morphdistill.distill.run import resume_distill, run_distill

        folder = Path(folder)
        ex = self.search_executor()
        ov = {k: v for k, v in overrides.items() if k not in ("assess_runs", "recipe")}
        if self._fresh(folder):
            # a named recipe (distill.toml) applies under the explicit keys
            keys = {"device": self.device, **ov, "assess_runs": overrides.get("assess_runs")}
            cfg = load_config(
                DistillConfig, "paper", None, {**keys, "recipe": overrides.get("recipe")}
            )
            if recordings is not None:
                ex["recordings"] = recordings
            run_distill(folder, map_run, cfg, **ex)
        else:
            resume_distill(folder, **ex)
        with self.executor() as e:
            return assess(folder, executor=e)


def student_name(spec: str, model: str) -> str:
    """The shared student folder name: top:10% -> top10_<model>, all / top:100% -> full_<model>,
    spread:35 -> spread35_<model>, best:N -> bestN_<model>."""
    s = spec.strip()
    if s in ("all", "top:100%"):
        tag = "full"
    elif s.startswith("top:"):
        tag = "top" + s[4:].rstrip("%").replace(".", "p")
    else:
        tag = s.replace(":", "")
    return f"{tag}_{model}"


# ---- running -------------------------------------------------------------------------------------


def _registry() -> dict[str, str]:
    from morphdistill.experiments.registry import STUDIES

    return dict(STUDIES)


def study_module(name: str) -> Any:
    """The module of study `name` (see experiments/registry.py).

    Raises:
        StudyError: unknown name, or a registered module that is not there yet.
    """
    reg = _registry()
    if name not in reg:
        raise StudyError(f"unknown study {name!r}; known: {', '.join(reg)}")
    try:
        return importlib.import_module(reg[name])
    except ModuleNotFoundError as exc:
        if exc.name == reg[name]:
            raise StudyError(
                f"study {name!r} is registered but {reg[name]} does not exist yet"
            ) from None
        raise


def available_studies() -> list[str]:
    """Registered studies whose module exists, in reproduce order."""
    out = []
    for name in _registry():
        try:
            study_module(name)
        except StudyError:
            continue
        out.append(name)
    return out


def _finish_stage(mod: Any, own: Sequence[Stage], commands: list[str]) -> Stage:
    """The stage `<study>/study` of study module `mod`, whose own stages are `own`."""
    name = mod.NAME
    # study.json names the study's stages as a whole: a shard is part of a listed stage
    stage_names = [s.name for s in own if not s.part_of]

    def finish(ctx: Context) -> dict[str, Any]:
        out = ctx.study_dir(name)
        out.mkdir(parents=True, exist_ok=True)
        doc = mod.summarize(ctx)
        figures = doc.get("figures", [])
        if ctx.preset == "smoke":  # a pipeline check: its numbers cannot agree or differ
            for f in figures:
                f["verdict_evidence"] = (
                    f"the rule gave {f.get('verdict')!r}: " + f.get("verdict_evidence", "")
                ).strip()
                f["verdict"] = "not judged"
                f["notes"] = (
                    "smoke preset: a check that the study runs; its numbers mean nothing. "
                    + f.get("notes", "")
                ).strip()
        stats = [s for f in figures for s in f.get("stats", [])]
        atomic_write_text(out / STATS_FILE, json.dumps(stats, indent=1) + "\n")
        atomic_write_text(out / COMMANDS_FILE, "".join(c + "\n" for c in commands))
        study = {
            "study": name,
            "preset": ctx.preset,
            "task": ctx.task,
            "seed": ctx.seed,
            "figures": figures,
            "configs": doc.get("configs", {}),
            "runs": doc.get("runs", {}),
            "stages": stage_names,
        }
        atomic_write_text(out / STUDY_FILE, json.dumps(study, indent=1) + "\n")  # last
        return {"figures": [f.get("number") for f in figures]}

    # the summary reads every stage of its study (their folders and results)
    return Stage(f"{name}/study", finish, cost=1.0, needs=tuple(s.name for s in own))


def plan(ctx: Context) -> list[Stage]:
    """Every stage of ctx.studies in order, shared stages once, each study's `/study` stage last
    among its own; in `order_stages` (checks the stage graph; the studies' order already follows
    it, so this is the serial order)."""
    seen: dict[str, Stage] = {}
    order: list[Stage] = []
    for name in ctx.studies:
        mod = study_module(name)
        own = list(mod.stages(ctx))
        commands = [c for s in own for c in s.commands]
        for s in [*own, _finish_stage(mod, own, commands)]:
            if s.name in seen:
                continue
            seen[s.name] = s
            order.append(s)
    return order_stages(order)


def _map_generation(run: Path) -> int:
    from morphdistill.search.archive_view import load_run_state

    return int(load_run_state(run)[2]["generation"])


def _check_map(run: Path, task: str | None) -> tuple[Path, str]:
    """(absolute path, task) of an explore run with a checkpoint; the task must match."""
    from morphdistill.search.runfolder import RunError, read_run_config
    from morphdistill.sim import get_task

    try:
        kind, cfg = read_run_config(run)
        if kind != "explore":
            raise StudyError(f"--map {run}: an {kind!r} run; give an explore (map) run")
        _map_generation(run)
    except RunError as exc:
        raise StudyError(f"--map {run}: {exc}") from None
    if task is not None and get_task(task).env_id != get_task(cfg.task).env_id:
        raise StudyError(f"--map {run} explored {cfg.task!r}; --task was {task!r}")
    return run.resolve(), cfg.task


def _write_stages(root: Path, records: list[dict]) -> None:
    atomic_write_text(root / STAGES_FILE, "".join(json.dumps(r) + "\n" for r in records))


def _read_doc(path: Path, root: Path) -> dict[str, Any]:
    """A study run's config.json, or a one-line StudyError naming the file and the fix."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        doc = exc
    if not isinstance(doc, dict) or not all(
        k in doc for k in ("kind", "studies", "preset", "task", "seed", "settings")
    ):
        why = f"{type(doc).__name__}: {doc}" if isinstance(doc, Exception) else "keys missing"
        raise StudyError(
            f"cannot read {path} ({why}); the run's record is damaged: restore the file, or start "
            f"again with --out (a new folder)"
        )
    return doc


def _read_stages(root: Path) -> list[dict[str, Any]]:
    """The finished stages of `root/stages.jsonl` (written atomically: a bad line is damage)."""
    path = root / STAGES_FILE
    if not path.exists():
        return []
    records = []
    try:
        lines = path.read_text().splitlines()
    except (OSError, ValueError) as exc:
        lines, bad = [], f"{type(exc).__name__}: {exc}"
    else:
        bad = ""
    for i, line in enumerate(lines, 1):
        try:
            r = json.loads(line)
        except ValueError:
            r = None
        if not (isinstance(r, dict) and isinstance(r.get("stage"), str)):
            bad = f"line {i} is not a stage record"
            break
        records.append(r)
    if bad:
        raise StudyError(
            f"cannot read {path} ({bad}); delete it to run every stage again (finished runs "
            f"continue from their checkpoints), then --resume {root}"
        )
    return records


def _readable_study(folder: Path) -> bool:
    try:
        return isinstance(json.loads((folder / STUDY_FILE).read_text()), dict)
    except (OSError, ValueError):
        return False


def run_studies(
    root: str | Path,
    studies: list[str] | None = None,
    *,
    kind: str = "study",
    preset: str = "smoke",
    task: str | None = "walker",
    seed: int = 0,
    resume: bool = False,
    executor: dict[str, Any] | None = None,
    echo: Callable[[str], None] | None = None,
    stop_after: int | None = None,
    map_run: str | Path | None = None,
    parallel_stages: bool = False,
    device: str = "cpu",
    remedies: Sequence[str] = (),
) -> Context:
    """Run (or continue) studies in the folder `root`.

    Args:
        root: the run folder; must not hold a run unless `resume`.
        studies: study names (registry order is the dependency order; ignored with `resume`).
        kind: "study" (one study, its files directly in root) or "reproduce".
        preset, task, seed: the run's budget, task and seed (ignored with `resume`).
        resume: continue from `root/config.json` and `root/stages.jsonl`.
        executor: {"executor", "workers", "address"}; may differ on resume (results do not).
        echo: where the stage lines go (default: stderr).
        stop_after: stop after this many stages are finished in total (tests).
        map_run: an existing, finished explore run to use (read-only) instead of growing RUN/map;
            its task is the run's task (ignored with `resume`).
        parallel_stages: with the dask executor, run every stage as a task on a Dask worker, as
            soon as the stages it needs are done (`_run_on_dask`); the driver only schedules
            and records. The tables are the serial run's.
        device: where every student and TD3 run trains: cpu, cuda or auto (`names.DEVICES`;
            ignored with `resume`, which keeps the run's). Checked here unless `parallel_stages`
            (then the workers train: a training stage asks for a `GPU_RESOURCE` worker).
        remedies: distillation recipes (`presets/distill.toml`) whose full-map Global FC students
            the unseen and scaling studies add beside the preset's (`with_remedies`; ignored
            with `resume`).

    Raises:
        StudyError: a bad name or preset, a folder that holds a run, or one that holds none;
            `parallel_stages` without the dask executor.
    """
    root = Path(root)
    say = echo or (lambda m: print(m, file=sys.stderr, flush=True))
    executor = {k: v for k, v in (executor or {}).items() if v is not None}
    if parallel_stages and executor.get("executor") != "dask":
        raise StudyError(
            f"parallel stages run on a Dask cluster: give --executor dask; got --executor "
            f"{executor.get('executor', 'serial')}"
        )
    if resume:
        if not (root / CONFIG_FILE).is_file():
            raise StudyError(f"--resume {root}: not a study run (no {CONFIG_FILE})")
        doc = _read_doc(root / CONFIG_FILE, root)
        if doc.get("kind") not in ("study", "reproduce"):
            raise StudyError(f"--resume {root}: a {doc.get('kind')!r} run, not a study run")
        from morphdistill.runs import warn_if_other_machine

        warn_if_other_machine(root)
        kind, studies = doc["kind"], list(doc["studies"])
        preset, task, seed = doc["preset"], doc["task"], int(doc["seed"])
        settings = doc["settings"]
        map_run = doc.get("map")
        device = doc.get("device", "cpu")  # a run made before --device trained on the CPU
    else:
        # in the order config.json keeps them (sorted keys), so that an uninterrupted run and a
        # resumed one (which reads them back from there) write the same study.json
        settings = json.loads(
            json.dumps(with_remedies(load_settings(preset), remedies), sort_keys=True)
        )
        studies = list(studies or [])
        for s in studies:
            study_module(s)  # fails on an unknown or missing study before anything is written
        from morphdistill.sim import UnknownTaskError, get_task

        try:
            if task is not None:
                get_task(task)
        except UnknownTaskError as exc:
            raise StudyError(f"--task: {exc}") from None
        if map_run is not None:
            map_run, task = _check_map(Path(map_run), task)
        task = task or "walker"
        if (root / CONFIG_FILE).exists():
            raise StudyError(f"{root} already holds a run; continue it with --resume {root}")
        if root.exists() and any(root.iterdir()):
            raise StudyError(f"{root} exists and is not empty; pick a new --out")
        doc = {
            "kind": kind,
            "studies": studies,
            "preset": preset,
            "task": task,
            "seed": seed,
            "settings": settings,
            "executor": executor,
            "device": device,
            "versions": versions("study"),
        }
        if map_run is not None:
            doc["map"] = str(map_run)
    _check_device(device, parallel_stages)
    ctx = Context(root, kind, tuple(studies), preset, task, seed, settings, executor)
    ctx.device = device
    if map_run is not None:
        ctx.external_map = Path(map_run)
    stages = plan(ctx)  # before anything is written: a study's stages() may check its inputs
    root.mkdir(parents=True, exist_ok=True)
    with run_lock(root):
        if not resume:
            write_config(root, doc, indent=1)
        records = _read_stages(root)
        done = {r["stage"]: r for r in records}
        for name in [n for n in done if n.endswith("/study")]:
            if not _readable_study(ctx.study_dir(name.removesuffix("/study"))):
                say(f"resume {root}: {name} runs again (its {STUDY_FILE} is missing or unreadable)")
                records = [r for r in records if r["stage"] != name]
                del done[name]
        for s in stages:  # shares of a stage that a run finished whole, before it was split
            if s.part_of in done and s.name not in done:
                done[s.name] = {"stage": s.name, "covered_by": s.part_of, "result": None}
        ctx.results.update({k: r.get("result") for k, r in done.items()})
        if ctx.external_map is not None and "map" in done:
            now = _map_generation(ctx.external_map)
            if now != done["map"]["result"].get("generation"):
                used = done["map"]["result"].get("generation")
                raise StudyError(
                    f"the map {ctx.external_map} is at generation {now}, but this run's finished "
                    f"stages used generation {used}: give studies a finished map (or a copy of it)"
                )
        cost = {s.name: s.cost + STAGE_OVERHEAD for s in stages}
        left_cost = sum(c for name, c in cost.items() if name not in done)
        spent = sum(float(r.get("elapsed_s", 0.0)) for r in records)
        # seconds per unit of cost, one per finished stage; the median ignores a stage that paid a
        # one-time price (numba compiling the engine, the first imports)
        rates = [
            float(r.get("elapsed_s", 0.0)) / cost[r["stage"]] for r in records if r["stage"] in cost
        ]
        t_start = time.monotonic()
        n = len(stages)
        if done:
            say(f"resume {root}: {len(done)} of {n} stages done ({_fmt_s(spent)} spent)")
        number = {s.name: k for k, s in enumerate(stages, 1)}

        def finished(name: str, result: Any, elapsed: float) -> None:
            """Record a finished stage in stages.jsonl and say how long it took."""
            nonlocal spent, left_cost
            rec = {
                "stage": name,
                "elapsed_s": round(elapsed, 3),
                "finished": _now(),
                "result": result,
            }
            records.append(rec)
            done[name] = rec
            ctx.results[name] = json.loads(json.dumps(result))
            _write_stages(root, records)
            spent += elapsed
            left_cost -= cost[name]
            rates.append(elapsed / cost[name])
            left = statistics.median(rates) * left_cost
            say(
                f"[{number[name]}/{n}] {name}: {_fmt_s(elapsed)} (elapsed {_fmt_s(spent)}, "
                f"about {_fmt_s(left)} left)"
            )

        if parallel_stages:
            _run_on_dask(ctx, stages, done, stop_after, finished)
        else:
            with ctx.shared_pool():
                _run_serially(ctx, stages, done, stop_after, finished)
        if len(done) == n:
            took = _fmt_s(time.monotonic() - t_start)
            say(f"{root}: all {n} stages done in {took} by this process")
    return ctx


def _check_device(device: str, parallel_stages: bool) -> None:
    """A device name the run can use: cuda needs a GPU here unless the workers train."""
    from morphdistill.names import DEVICES
    from morphdistill.validation import resolve_device

    if device not in DEVICES:
        raise StudyError(f"--device must be one of {', '.join(DEVICES)}; got {device!r}")
    if not parallel_stages:
        resolve_device(device, StudyError)


def _run_serially(
    ctx: Context,
    stages: list[Stage],
    done: dict[str, Any],
    stop_after: int | None,
    finished: Callable[[str, Any, float], None],
) -> None:
    """Run the stages not in `done` one after another in this process."""
    for stage in stages:
        if stage.name in done:
            continue
        if stop_after is not None and len(done) >= stop_after:
            break
        t0 = time.monotonic()
        try:
            result = stage.run(ctx)
        except (StudyError, UsageError):
            raise  # already names the run and the fix
        except MorphdistillError as exc:  # a library's error about its input or its run
            raise _stage_error(stage.name, exc, ctx.root) from None
        finished(stage.name, result, time.monotonic() - t0)


def _stage_error(name: str, exc: BaseException, root: Path) -> BaseException:
    """What a run raises for a stage that raised `exc`: our own errors as they are (they name the
    run and the fix), a library's error about its input or its run as a one-line StudyError,
    anything else (a bug) unchanged."""
    if isinstance(exc, StudyError | UsageError) or not isinstance(exc, MorphdistillError):
        return exc
    return StudyError(
        f"stage {name}: {exc}; the finished stages are kept: fix the cause and continue with "
        f"--resume {root}"
    )


# ---- stages as Dask tasks ------------------------------------------------------------------------

_POLL_S = 0.2  # how often the driver looks at its stages and its scheduler while it waits


def _stage_task(spec: dict[str, Any], name: str, results: dict[str, Any]) -> tuple[Any, float]:
    """Run stage `name` of the run `spec` (Context's fields) on a Dask worker: the worker builds
    the run's stages itself (stages hold closures; their names and settings are what travels),
    episodes run on the worker. Returns (the stage's JSON-able result, seconds it took)."""
    ctx = Context(
        Path(spec["root"]),
        spec["kind"],
        tuple(spec["studies"]),
        spec["preset"],
        spec["task"],
        int(spec["seed"]),
        spec["settings"],
        {"executor": "serial"},
        dict(results),
    )
    ctx.device = spec["device"]
    if spec["map"] is not None:
        ctx.external_map = Path(spec["map"])
    stage = next((s for s in plan(ctx) if s.name == name), None)
    if stage is None:
        raise StudyError(f"stage {name!r} is no stage of the run in {spec['root']}")
    with stage_lock(ctx.root, name):
        t0 = time.monotonic()
        result = stage.run(ctx)
    return json.loads(json.dumps(result)), time.monotonic() - t0


STAGE_LOCKS = ".stage-locks"  # RUN/.stage-locks/<stage>.lock: the worker running each stage


@contextlib.contextmanager
def stage_lock(root: Path, name: str) -> Iterator[Path]:
    """Hold an exclusive OS lock on `root/.stage-locks/<name>.lock` for the block, waiting for
    its holder if another process has it.

    A driver killed mid-run leaves its running stages running: the scheduler forgets their tasks,
    but a worker cannot stop a task in its thread, so it runs on to its end. The resumed driver
    submits such a stage again, maybe to another worker; this lock makes that task wait for the
    orphan rather than write the same folders at the same time (one would remove or lock out the
    other's run folder), then run the stage as a resume (the orphan's work is kept, the result
    the same). The kernel drops the lock however its holder ends (a killed worker included).
    """
    import fcntl

    path = Path(root) / STAGE_LOCKS / (name.replace("/", "__") + ".lock")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            yield path
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _run_on_dask(
    ctx: Context,
    stages: list[Stage],
    done: dict[str, Any],
    stop_after: int | None,
    finished: Callable[[str, Any, float], None],
) -> None:
    """Run the stages not in `done` as Dask tasks, each submitted once the stages it needs are
    done, the longest remaining path first (`remaining_path`), and `finished(name, result,
    seconds)` for each as it ends (in serial order among those that end together).

    A stage that fails stops new submissions; the stages already running are waited for and
    recorded, then its error is raised. Workers must have one thread each: stages share nothing
    but their folders, and two in one process would share its plotting and torch state. With
    `ctx.device` cuda a stage that `trains` asks for the worker resource `GPU_RESOURCE` (Dask's
    `resources=`), so only a worker that declares it runs it; the others run anywhere.

    Raises:
        StudyError: workers with several threads, a lost scheduler, a failed stage (a library
            error; other errors as raised).
        ExecutorError: no dask installed, no scheduler at the address.
    """
    spec = {
        "root": str(ctx.root.resolve()),  # workers may start elsewhere: an absolute folder
        "kind": ctx.kind,
        "studies": list(ctx.studies),
        "preset": ctx.preset,
        "task": ctx.task,
        "seed": ctx.seed,
        "settings": ctx.all_settings,
        "map": None if ctx.external_map is None else str(ctx.external_map.resolve()),
        "device": ctx.device,
    }
    costs = {s.name: s.cost + STAGE_OVERHEAD for s in stages}
    priority = remaining_path(costs, {s.name: s.needs for s in stages})
    index = {s.name: i for i, s in enumerate(stages)}
    where = ctx.executor_kw.get("address") or "the local cluster"
    with ctx.executor() as ex:
        client = ex.client
        threads = {
            w: info.get("nthreads", 1)
            for w, info in client.scheduler_info().get("workers", {}).items()
        }
        many = {w: t for w, t in threads.items() if t > 1}
        if many:
            raise StudyError(
                f"parallel stages need Dask workers of one thread each (`dask worker --nthreads "
                f"1`); {where} has {len(many)} with more: {sorted(many.values())}"
            )
        gpu = {GPU_RESOURCE: 1} if ctx.device == "cuda" else None  # `auto` runs anywhere
        if (
            gpu
            and threads
            and not any(
                info.get("resources", {}).get(GPU_RESOURCE)
                for info in client.scheduler_info().get("workers", {}).values()
            )
        ):
            raise StudyError(
                f"--device cuda with --parallel-stages: the students and TD3 runs wait for a "
                f"worker with a GPU, and none of the {len(threads)} workers at {where} declares "
                f"one; start GPU workers with `dask worker ADDRESS --nthreads 1 --resources "
                f"{GPU_RESOURCE}=1`, or give --device cpu / auto"
            )
        running: dict[Any, str] = {}
        submitted: set[str] = set(done)
        error: BaseException | None = None
        while True:
            for s in stages if error is None else []:
                if stop_after is not None and len(done) + len(running) >= stop_after:
                    break
                if s.name not in submitted and all(w in done for w in s.needs):
                    fut = client.submit(
                        _stage_task,
                        spec,
                        s.name,
                        dict(ctx.results),
                        key=f"stage-{s.name}-{uuid.uuid4().hex[:8]}",
                        pure=False,
                        priority=priority[s.name],
                        resources=gpu if s.trains else None,
                    )
                    running[fut] = s.name
                    submitted.add(s.name)
            if not running:
                break
            ended = [f for f in running if f.done()]
            if not ended:  # stages take seconds to days: a short sleep costs nothing
                time.sleep(_POLL_S)
            if client.status != "running":
                raise StudyError(
                    f"lost the Dask scheduler at {where}; the finished stages are kept: continue "
                    f"with --resume {ctx.root}"
                )
            for fut in sorted(ended, key=lambda f: index[running[f]]):
                name = running.pop(fut)
                try:
                    result, elapsed = fut.result()
                except Exception as exc:  # the stage's own error, sent back by the worker
                    error = error or _stage_error(name, exc, ctx.root)
                    continue
                finished(name, result, elapsed)
        if error is not None:
            raise error


def usage(exc: Exception) -> UsageError:
    """A library error as the CLI's one-line UsageError."""
    return UsageError(str(exc))
