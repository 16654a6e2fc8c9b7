"""What the server may show: the runs and controller files of the folders given on its command
line, read once at start, and every check of a request against them.

A client names a run by its folder's name and a controller by an id built from that name, never
by a path:

    random              evaluate's `--controller random` (Global FC init drawn from the seed)
    RUN:student         a distillation run's student (RUN/student.npz)
    RUN:elite:V,A       the elite of a map's cell (V voxels, A active voxels)
    RUN:closest         the map elite closest to the requested body (Hamming distance over the
                        25 cells, the fitter elite on ties: the baseline of the unseen-body study)
    RUN:file:NAME.npz   a controller file at the top of a served folder (any folder of .npz
                        files; an evolve run's best controller)

A distillation run also brings its own map run(s), read from its config, when they still exist.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill import bodies as B
from morphdistill.errors import MorphdistillError
from morphdistill.runs import CONFIG_FILE
from morphdistill.validation import SEED_MAX, check_int

MAX_ID = 300  # longest controller id accepted (names are folder names)
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")


class ServeError(MorphdistillError, ValueError):
    """A request (or a served folder) the server refuses; `status` is the HTTP status."""

    def __init__(self, message: str, status: int = 422) -> None:
        super().__init__(message)
        self.status = status


@dataclass
class MapRun:
    """A MAP-Elites run: its elites best first (`distill.teachers.load_map`)."""

    name: str
    path: Path
    task: str
    kind: str
    bodies: np.ndarray  # (M, 5, 5) int8
    params: np.ndarray  # (M, P) float64
    fitness: np.ndarray  # (M,) float64
    cells: np.ndarray  # (M, 2) int64 (voxels, active)
    students: list[str] = field(default_factory=list)


@dataclass
class StudentRun:
    """A distillation run's student and the names of its maps among the served runs."""

    name: str
    path: Path
    task: str
    kind: str
    params: np.ndarray
    maps: list[str] = field(default_factory=list)


@dataclass
class ControllerFolder:
    """The readable controller files at the top of a folder (an evolve run or any folder)."""

    name: str
    path: Path
    task: str | None
    files: dict[str, tuple[str, np.ndarray]]  # file name -> (kind, params)
    skipped: dict[str, str]  # file name -> why it cannot be used


@dataclass(frozen=True)
class EpisodeJob:
    """One episode for a worker: everything `episodes.play` needs, picklable."""

    task: str
    body: np.ndarray  # (5, 5) int8
    kind: str
    params: np.ndarray  # (P,) float64
    seed: int
    decisions: int
    backend: str


def _unique_name(path: Path, taken: dict[str, Any]) -> str:
    base = path.resolve().name or "run"
    base = base if _NAME.fullmatch(base) else re.sub(r"[^A-Za-z0-9._+-]", "_", base).lstrip("._")
    name, k = base or "run", 2
    while name in taken:
        name, k = f"{base}-{k}", k + 1
    return name


def _controller_files(folder: Path) -> tuple[dict, dict]:
    from morphdistill.controllers import ControllerFileError, load_controller

    files, skipped = {}, {}
    for path in sorted(folder.glob("*.npz")):
        if not _NAME.fullmatch(path.name):
            skipped[path.name] = "the name has characters a controller id cannot hold"
            continue
        try:
            kind, params, _ = load_controller(path)
        except ControllerFileError as exc:
            skipped[path.name] = str(exc)
            continue
        files[path.name] = (kind, params)
    return files, skipped


def _task_id(task: Any) -> str:
    """A run's task as its versioned id (`walker-v1`), as the page lists tasks."""
    from morphdistill.sim import UnknownTaskError, get_task

    try:
        return get_task(str(task)).task_id
    except UnknownTaskError as exc:
        raise ServeError(f"serve: {exc}") from None


def _read_json(path: Path) -> dict | None:
    import json

    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


class Catalog:
    """The served runs, by name, and the checks of every request against them.

    Args:
        folders: the RUN arguments of `morphdistill serve`: explore runs (maps), distill runs
            (students), evolve runs or folders holding controller files.
        backend: the physics backend every episode runs on.

    Raises:
        ServeError: a folder that is missing or holds nothing the server can show.
    """

    def __init__(self, folders: Sequence[str | Path], backend: str = "engine") -> None:
        self.backend = backend
        self.runs: dict[str, MapRun | StudentRun | ControllerFolder] = {}
        self._by_path: dict[Path, str] = {}
        for folder in folders:
            self._add(Path(folder), given=True)
        for run in self.runs.values():
            if isinstance(run, StudentRun):
                for m in run.maps:
                    self.runs[m].students.append(run.name)

    # -- loading ---------------------------------------------------------------------------

    def _add(self, path: Path, given: bool) -> str | None:
        real = path.resolve()
        if real in self._by_path:
            return self._by_path[real]
        if not path.is_dir():
            if given:
                what = "does not exist" if not path.exists() else "is a file, not a folder"
                raise ServeError(f"serve: RUN {path} {what}")
            return None
        doc = _read_json(path / CONFIG_FILE) or {}
        kind = doc.get("kind")
        name = _unique_name(path, self.runs)
        if kind == "explore":
            run = self._load_map(name, path)
        elif kind == "distill":
            run = self._load_student(name, path, doc)
        else:
            files, skipped = _controller_files(path)
            if not files:
                why = "; ".join(f"{k}: {v}" for k, v in skipped.items())
                raise ServeError(
                    f"serve: {path} is not an explore or distill run and holds no usable "
                    "controller file (*.npz at its top)" + (f" ({why})" if why else "")
                )
            task = None
            if kind == "evolve":
                task = _task_id((doc.get("config") or {}).get("task", "walker"))
            run = ControllerFolder(name, path, task, files, skipped)
        self.runs[name] = run
        self._by_path[real] = name
        return name

    def _load_map(self, name: str, path: Path) -> MapRun:
        from morphdistill.distill.teachers import TeacherError, load_map
        from morphdistill.search.runfolder import RunError, read_run_config

        try:
            _, cfg = read_run_config(path)
            t = load_map(path)
        except (TeacherError, RunError) as exc:
            raise ServeError(f"serve: {exc}") from None
        return MapRun(
            name, path, _task_id(cfg.task), cfg.controller, t.bodies, t.params, t.fitness, t.cells
        )

    def _load_student(self, name: str, path: Path, doc: dict) -> StudentRun:
        from morphdistill.controllers import ControllerFileError, load_controller

        student = path / "student.npz"
        if not student.is_file():
            raise ServeError(f"serve: distill run {path} has no student.npz yet (still training?)")
        try:
            kind, params, _ = load_controller(student)
        except ControllerFileError as exc:
            raise ServeError(f"serve: {exc}") from None
        run = StudentRun(name, path, _task_id(doc.get("task", "walker")), kind, params)
        self.runs[name] = run  # taken before its maps pick their names
        maps = doc.get("map")
        for m in [maps] if isinstance(maps, str) else maps or []:
            mp = Path(m) if Path(m).is_absolute() else path / m
            found = _read_json(mp / CONFIG_FILE) if mp.is_dir() else None
            if found and found.get("kind") == "explore":
                run.maps.append(self._add(mp, given=False))
        return run

    # -- what the page lists ---------------------------------------------------------------

    def describe(self) -> dict[str, Any]:
        """The runs and controllers for `GET /api/catalog`."""
        from morphdistill.report.gif import COLOURS
        from morphdistill.sim import TASKS

        runs, controllers = (
            [],
            [
                {
                    "id": "random",
                    "label": "random Global FC (drawn from the seed, as evaluate does)",
                    "task": None,
                    "kind": "global_fc",
                }
            ],
        )
        for run in self.runs.values():
            if isinstance(run, MapRun):
                runs.append(
                    {
                        "name": run.name,
                        "type": "map",
                        "task": run.task,
                        "elites": len(run.fitness),
                        "students": run.students,
                    }
                )
                controllers.append(
                    {
                        "id": f"{run.name}:closest",
                        "label": f"{run.name}: elite of the closest body",
                        "task": run.task,
                        "kind": run.kind,
                    }
                )
            elif isinstance(run, StudentRun):
                runs.append({"name": run.name, "type": "student", "task": run.task})
                controllers.append(
                    {
                        "id": f"{run.name}:student",
                        "label": f"{run.name}: student ({run.kind})",
                        "task": run.task,
                        "kind": run.kind,
                    }
                )
            else:
                runs.append(
                    {
                        "name": run.name,
                        "type": "controllers",
                        "task": run.task,
                        "skipped": run.skipped,
                    }
                )
                for fname, (kind, _) in run.files.items():
                    controllers.append(
                        {
                            "id": f"{run.name}:file:{fname}",
                            "label": f"{run.name}: {fname} ({kind})",
                            "task": run.task,
                            "kind": kind,
                        }
                    )
        for entry in runs:  # `morphdistill report` output, served at /report/NAME
            entry["report"] = (self.runs[entry["name"]].path / "report.html").is_file()
        return {
            "runs": runs,
            "controllers": controllers,
            "tasks": [
                {"id": t.task_id, "name": t.name, "max_decisions": t.max_decisions}
                for t in TASKS.values()
            ],
            "backend": self.backend,
            "materials": {
                "0": "empty",
                "1": "rigid",
                "2": "soft",
                "3": "horizontal actuator",
                "4": "vertical actuator",
            },
            "colours": {"0": "#ffffff", **{str(k): v for k, v in COLOURS.items()}},
            "named_bodies": {n: B.format_body(B.named_body(n)) for n in B.NAMED_BODIES},
            "seed_max": SEED_MAX,
        }

    def map_view(self, name: str) -> dict[str, Any]:
        """A map's filled cells for the heatmap (`GET /api/map/NAME`)."""
        run = self._run(name, "map")
        return {
            "name": run.name,
            "task": run.task,
            "students": run.students,
            "cells": [
                {
                    "voxels": int(c[0]),
                    "active": int(c[1]),
                    "fitness": float(f),
                    "body": B.format_body(b),
                }
                for c, f, b in zip(run.cells, run.fitness, run.bodies, strict=True)
            ],
        }

    # -- request checks --------------------------------------------------------------------

    def check_body(self, body: Any) -> dict[str, Any]:
        """Validity, descriptors and (per served map) the closest elite of a drawn body.

        Invalid bodies are answered, not refused: `valid` false and the reason.
        """
        arr = parse_body(body)
        voxels, active = B.descriptors(arr)
        out: dict[str, Any] = {
            "text": B.format_body(arr),
            "voxels": voxels,
            "active": active,
            "valid": True,
            "reason": None,
            "closest": {},
        }
        try:
            B.validate(arr)
        except B.InvalidBodyError as exc:
            out.update(valid=False, reason=str(exc))
            return out
        for run in self.runs.values():
            if isinstance(run, MapRun) and len(run.fitness):
                i, dist = closest_elite(run, arr)
                out["closest"][run.name] = {
                    "voxels": int(run.cells[i][0]),
                    "active": int(run.cells[i][1]),
                    "distance": dist,
                    "fitness": float(run.fitness[i]),
                    "body": B.format_body(run.bodies[i]),
                }
        return out

    def episode_job(
        self, body: Any, controller: str, task: str | None, seed: int, decisions: int | None
    ) -> tuple[EpisodeJob, dict[str, Any]]:
        """Check an episode request; returns the job and what to tell the client about it.

        Raises:
            ServeError: an invalid body, an unknown or path-like controller, a seed or a number
                of decisions out of range, an unknown task.
        """
        from morphdistill.sim import UnknownTaskError, get_task

        arr = parse_body(body)
        try:
            arr = B.validate(arr)
        except B.InvalidBodyError as exc:
            raise ServeError(f"invalid body: {exc}") from None
        check_int(ServeError, "seed", seed, 0, SEED_MAX)
        kind, params, default_task, about = self._controller(controller, arr, seed)
        try:
            spec = get_task(task or default_task or "walker")
        except (UnknownTaskError, AttributeError) as exc:
            raise ServeError(str(exc)) from None
        if decisions is None:
            decisions = spec.max_decisions
        check_int(
            ServeError, "decisions", decisions, 1, spec.max_decisions, f" ({spec.task_id}'s limit)"
        )
        job = EpisodeJob(spec.task_id, arr, kind, params, seed, decisions, self.backend)
        return job, {"controller": controller, "kind": kind, **about}

    def _run(self, name: str, want: str | None = None):
        check_name(name, "run")
        if name not in self.runs:
            known = ", ".join(self.runs) or "none"
            raise ServeError(f"unknown run {name!r}; this server serves: {known}", 404)
        run = self.runs[name]
        types = {"map": MapRun, "student": StudentRun, "controllers": ControllerFolder}
        if want is not None and not isinstance(run, types[want]):
            raise ServeError(f"run {name!r} is not a {want} run", 404)
        return run

    def _controller(self, cid: Any, body: np.ndarray, seed: int):
        """(kind, params, the controller's task or None, details) of a controller id."""
        if not isinstance(cid, str) or not cid or len(cid) > MAX_ID:
            raise ServeError(f"controller must be an id of at most {MAX_ID} characters")
        if cid == "random":
            from morphdistill.controllers import init_params

            # as `evaluate --controller random --seed SEED`
            return "global_fc", init_params("global_fc", np.random.default_rng(seed)), None, {}
        name, _, rest = cid.partition(":")
        check_name(name, "controller", cid)
        run = self._run(name)
        what, _, arg = rest.partition(":")
        if isinstance(run, StudentRun) and rest == "student":
            return run.kind, run.params, run.task, {}
        if isinstance(run, MapRun) and what in ("elite", "closest"):
            if what == "closest" and not arg:
                if not len(run.fitness):
                    raise ServeError(f"map {name!r} has no elites yet", 404)
                i, dist = closest_elite(run, body)
            elif what == "elite":
                i = self._cell(run, arg)
                dist = int(B.hamming(run.bodies[i], body))
            else:
                raise ServeError(f"unknown controller {cid!r}; use {name}:closest")
            cell = [int(run.cells[i][0]), int(run.cells[i][1])]
            about = {"cell": cell, "distance": dist, "map_fitness": float(run.fitness[i])}
            return run.kind, run.params[i], run.task, about
        if isinstance(run, ControllerFolder) and what == "file":
            check_name(arg, "controller file", cid)
            if arg not in run.files:
                known = ", ".join(run.files)
                raise ServeError(f"{name!r} has no controller file {arg!r}; it has: {known}", 404)
            kind, params = run.files[arg]
            return kind, params, run.task, {}
        forms = {
            MapRun: f"{name}:elite:V,A or {name}:closest",
            StudentRun: f"{name}:student",
            ControllerFolder: f"{name}:file:NAME.npz",
        }[type(run)]
        raise ServeError(f"unknown controller {cid!r}; run {name!r} offers {forms}", 404)

    @staticmethod
    def _cell(run: MapRun, arg: str) -> int:
        try:
            v, a = (int(x) for x in arg.split(","))
        except ValueError:
            raise ServeError(
                f"an elite is named by its cell, RUN:elite:VOXELS,ACTIVE (e.g. "
                f"{run.name}:elite:12,4); got {arg!r}"
            ) from None
        hit = np.flatnonzero((run.cells[:, 0] == v) & (run.cells[:, 1] == a))
        if not hit.size:
            raise ServeError(f"map {run.name!r} has no elite in cell ({v}, {a})", 404)
        return int(hit[0])


def check_name(name: Any, what: str, full: str | None = None) -> None:
    """Refuse anything but a plain served name (no path, no '..', no separators)."""
    shown = full if full is not None else name
    if not isinstance(name, str) or not name:
        raise ServeError(f"{what} name must be a non-empty string; got {shown!r}")
    if "/" in name or "\\" in name or name.startswith(".") or "\x00" in name:
        raise ServeError(
            f"{what} {shown!r} names a path; the server serves only the runs given on its "
            "command line, by their names (GET /api/catalog lists them)",
            400,
        )
    if not _NAME.fullmatch(name):
        raise ServeError(f"{what} {shown!r} is not a served name (letters, digits, . _ + -)", 400)


def parse_body(body: Any) -> np.ndarray:
    """A body from a request: text form, a named body, or 5 rows of 5 materials.

    Raises:
        ServeError: not a 5x5 grid of materials 0-4 (validity is checked separately).
    """
    try:
        if isinstance(body, str):
            if len(body) > 64:
                raise B.InvalidBodyError("body text must be 5 rows of 5 characters joined by '/'")
            text = body.strip()
            return B.named_body(text) if text in B.NAMED_BODIES else B.parse_body(text)
        if isinstance(body, list) and all(isinstance(r, list) for r in body):
            if any(isinstance(v, bool) or not isinstance(v, int) for r in body for v in r):
                raise B.InvalidBodyError("body must hold integer materials 0-4")
            if len(body) != 5 or any(len(r) != 5 for r in body):
                raise B.InvalidBodyError("body must be 5 rows of 5 materials 0-4")
            return B.as_body(np.array(body, dtype=np.int64))
    except B.InvalidBodyError as exc:
        raise ServeError(f"invalid body: {exc}") from None
    raise ServeError(
        "body must be text ('...../33333/...', rows top to bottom), a named body "
        f"({', '.join(B.NAMED_BODIES)}) or 5 lists of 5 materials 0-4"
    )


def closest_elite(run: MapRun, body: np.ndarray) -> tuple[int, int]:
    """(index, Hamming distance) of the map body closest to `body`, the fitter on ties (the map
    is best first), as `experiments.unseen.unseen_bodies` picks its baseline."""
    dist = (run.bodies.reshape(len(run.bodies), -1) != np.asarray(body).reshape(1, -1)).sum(1)
    i = int(np.argmin(dist))
    return i, int(dist[i])
