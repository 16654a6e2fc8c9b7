"""MAP-Elites on a pyribs GridArchive with the authors' emitter (docs/paper-facts.md, section 6).

The map has one cell per (number of voxels, number of active voxels), each 1..25 (25 x 25 = 625
cells, 300 of them reachable). Per generation the emitter picks min(16, filled) *distinct* filled
cells uniformly at random and makes one child from each: with probability 0.5 a body mutation
(the controller weights are copied unchanged), otherwise a controller mutation (N(0, 0.1) added to
every weight, the body copied unchanged). While the map is empty, a generation is 16 random bodies
with freshly initialised Global FC controllers. A child replaces an elite only if strictly fitter.

The searcher is ask/tell and never calls the simulator::

    me = MapElites(MapElitesParams(), seed=0)
    while ...:
        batch = me.ask()                   # Genomes: bodies (B, 5, 5) int8, params (B, P) float64
        me.tell(evaluate(task, batch.bodies, batch.params, ...).fitness)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from morphdistill.bodies import descriptors, mutate_body, random_body

GRID_DIMS = (25, 25)
# Cells are centred on integers: measure 1 lands in cell 0, ..., measure 25 in cell 24.
GRID_RANGES = ((0.5, 25.5), (0.5, 25.5))
N_CELLS = GRID_DIMS[0] * GRID_DIMS[1]
# QD score = sum over filled cells of (fitness - QD_OFFSET). The paper's reward floor is about -8
# (-5 for 100 decisions without progress, -3 on instability, a little backwards motion), so -10
# keeps every elite's contribution positive in practice.
QD_OFFSET = -10.0

InitParamsFn = Callable[[np.random.Generator], np.ndarray]


def default_init_params(kind: str = "global_fc") -> InitParamsFn:
    """A fresh controller initialiser (PyTorch default init, seeded from the generator)."""

    def init(rng: np.random.Generator) -> np.ndarray:
        from morphdistill.controllers import init_params

        return np.asarray(init_params(kind, rng), dtype=np.float64)

    return init


@dataclass(frozen=True)
class Genomes:
    """A batch of genomes.

    Attributes:
        bodies: (B, 5, 5) int8.
        params: (B, P) float64 flat controller weights.
        origin: (B,) str, how each was made: "random", "body" or "controller" (mutation), "init".
        parent: (B,) int64, the parent's map cell (MAP-Elites) or id (AFPO); -1 for newcomers.
    """

    bodies: np.ndarray
    params: np.ndarray
    origin: tuple[str, ...]
    parent: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.bodies)


@dataclass(frozen=True)
class MapElitesParams:
    """The searcher's hyper-parameters (the paper's values by default).

    Attributes:
        batch_size: parents picked per generation, and size of the first (random) generation.
        n_random: extra random newcomers per generation (the authors' `--nr_random_individual`).
        body_mutation_prob: chance that a child is a body mutation (else a controller mutation).
        sigma: standard deviation of the Gaussian added to every weight by a controller mutation.
        voxel_mutation_rate: per-voxel material change probability of a body mutation.
        controller: controller kind whose weights are evolved.
    """

    batch_size: int = 16
    n_random: int = 0
    body_mutation_prob: float = 0.5
    sigma: float = 0.1
    voxel_mutation_rate: float = 0.1
    controller: str = "global_fc"

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1; got {self.batch_size}")
        if self.n_random < 0:
            raise ValueError(f"n_random must be >= 0; got {self.n_random}")
        if not 0.0 <= self.body_mutation_prob <= 1.0:
            raise ValueError(f"body_mutation_prob must be in [0, 1]; got {self.body_mutation_prob}")
        if self.sigma < 0:
            raise ValueError(f"sigma must be >= 0; got {self.sigma}")


def mutate_controller(params: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    """Add N(0, sigma) to every weight (the authors' brain mutation)."""
    params = np.asarray(params, dtype=np.float64)
    return params + rng.normal(0.0, sigma, size=params.shape)


def emit_children(
    bodies: np.ndarray,
    params: np.ndarray,
    rng: np.random.Generator,
    *,
    body_mutation_prob: float = 0.5,
    sigma: float = 0.1,
    voxel_mutation_rate: float = 0.1,
) -> Genomes:
    """One mutated child per parent: a body mutation or a controller mutation, never both.

    Args:
        bodies: (n, 5, 5) int8 parent bodies.
        params: (n, P) float64 parent weights.
        rng: the searcher's generator.

    Returns:
        Genomes of length n; child i descends from parent i.
    """
    child_bodies = np.array(bodies, dtype=np.int8, copy=True)
    child_params = np.array(params, dtype=np.float64, copy=True)
    origin = []
    for i in range(len(child_bodies)):
        if rng.random() < body_mutation_prob:
            child_bodies[i] = mutate_body(child_bodies[i], rng, voxel_mutation_rate)
            origin.append("body")
        else:
            child_params[i] = mutate_controller(child_params[i], rng, sigma)
            origin.append("controller")
    return Genomes(child_bodies, child_params, tuple(origin))


def count_migrations(
    origin: np.ndarray, parent_cell: np.ndarray, child_cell: np.ndarray, inserted: np.ndarray
) -> int:
    """Migrations in one generation: body-mutated children that became the elite of a cell other
    than their parent's (the paper's section 5: "solutions that move from one cell of the map to
    another via a mutation to their morphology").

    Args:
        origin: (B,) str, "body" for a body mutation ("controller", "random" otherwise).
        parent_cell: (B,) int, the parent's cell index (-1 for random newcomers).
        child_cell: (B,) int, the cell the child's descriptors fall in.
        inserted: (B,) bool, the child entered its cell (new cell or a fitter elite).
    """
    origin = np.asarray(origin)
    parent_cell = np.asarray(parent_cell, dtype=np.int64)
    child_cell = np.asarray(child_cell, dtype=np.int64)
    inserted = np.asarray(inserted, dtype=bool)
    moved = (origin == "body") & (parent_cell >= 0) & (child_cell != parent_cell)
    return int(np.sum(moved & inserted))


def random_genomes(n: int, rng: np.random.Generator, init_params: InitParamsFn) -> Genomes:
    """n random bodies, each with a freshly initialised controller."""
    bodies, params = [], []
    for _ in range(n):
        bodies.append(random_body(rng))
        params.append(init_params(rng))
    if n == 0:
        return Genomes(np.zeros((0, 5, 5), np.int8), np.zeros((0, 0)), (), np.zeros(0, np.int64))
    return Genomes(np.stack(bodies), np.stack(params), ("random",) * n, np.full(n, -1, np.int64))


def pick_parent_cells(filled: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """min(n, len(filled)) distinct cells of `filled` (sorted int indices), uniformly at random."""
    k = min(n, len(filled))
    return filled[rng.choice(len(filled), size=k, replace=False)]


def _make_archive(solution_dim: int) -> Any:
    from ribs.archives import GridArchive

    return GridArchive(
        solution_dim=solution_dim,
        dims=GRID_DIMS,
        ranges=GRID_RANGES,
        qd_score_offset=QD_OFFSET,
        extra_fields={"body": ((25,), np.int8)},
        dtype=np.float64,
    )


class MapElites:
    """MAP-Elites over (body, Global FC weights); ask/tell, state in `state_dict()`.

    Args:
        params: hyper-parameters.
        seed: seed (or SeedSequence) of the searcher's own generator.
        init_params: controller initialiser (default: the Global FC's PyTorch default init).
    """

    def __init__(
        self,
        params: MapElitesParams | None = None,
        seed: int | np.random.SeedSequence = 0,
        init_params: InitParamsFn | None = None,
    ) -> None:
        self.params = params or MapElitesParams()
        self._init_params = init_params or default_init_params(self.params.controller)
        self.rng = np.random.default_rng(seed)
        self.archive: Any = None  # made at the first tell, once the weight count is known
        self.generation = 0  # completed ask/tell cycles
        self.n_evaluations = 0
        self.n_failed = 0
        self._pending: Genomes | None = None
        self._committed_rng = self.rng.bit_generator.state

    # -- ask / tell -------------------------------------------------------------------------
    def ask(self) -> Genomes:
        """The next batch: 16 random genomes while the map is empty, else one mutated child of
        each of min(16, filled) distinct elites; `n_random` random newcomers are appended."""
        # Asking again without telling discards the earlier batch and starts from the same state.
        self.rng.bit_generator.state = self._committed_rng
        p = self.params
        if self.archive is None or self.archive.empty:
            # as the authors' code: the initial parents plus the per-generation newcomers
            batch = random_genomes(p.batch_size + p.n_random, self.rng, self._init_params)
        else:
            cells = pick_parent_cells(self.filled_cells(), p.batch_size, self.rng)
            _, elites = self.archive.retrieve(self.cell_measures(cells))
            children = emit_children(
                elites["body"].reshape(-1, 5, 5),
                elites["solution"],
                self.rng,
                body_mutation_prob=p.body_mutation_prob,
                sigma=p.sigma,
                voxel_mutation_rate=p.voxel_mutation_rate,
            )
            batch = Genomes(children.bodies, children.params, children.origin, cells)
            if p.n_random:
                extra = random_genomes(p.n_random, self.rng, self._init_params)
                batch = Genomes(
                    np.concatenate([children.bodies, extra.bodies]),
                    np.concatenate([children.params, extra.params]),
                    children.origin + extra.origin,
                    np.concatenate([cells, np.full(p.n_random, -1, np.int64)]),
                )
        self._pending = batch
        return batch

    @property
    def n_params(self) -> int:
        """P, the length of a genome's controller parameters."""
        return len(self._init_params(np.random.default_rng(0)))

    def ask_items(self) -> tuple[np.ndarray, np.ndarray]:
        """The shape every searcher asks in: the (n, 5, 5) bodies and (n, P) params to evaluate
        this generation (here the genomes of `ask` themselves)."""
        batch = self.ask()
        return batch.bodies, batch.params

    def tell_items(self, fitness: np.ndarray) -> dict[str, int]:
        """The shape every searcher is told in: fitness (n,) of `ask_items`' items in order."""
        return self.tell(fitness)

    def tell(self, fitness: np.ndarray) -> dict[str, int]:
        """Insert the asked batch: a child enters its cell if empty or strictly fitter.

        Args:
            fitness: (B,) float64, NaN for failed evaluations (those are dropped).

        Returns:
            counts: {"new": cells discovered, "improved": elites replaced, "failed": NaN,
                "migrations": body-mutated children that became the elite of another cell
                than their parent's (`count_migrations`)}.
        """
        if self._pending is None:
            raise RuntimeError("tell() without a pending ask(); call ask() first")
        batch = self._pending
        fitness = np.asarray(fitness, dtype=np.float64)
        if fitness.shape != (len(batch),):
            raise ValueError(f"fitness must have shape ({len(batch)},); got {fitness.shape}")
        if self.archive is None:
            self.archive = _make_archive(batch.params.shape[1])
        ok = np.isfinite(fitness)
        counts = {"new": 0, "improved": 0, "failed": int((~ok).sum()), "migrations": 0}
        if ok.any():
            meas = np.array([descriptors(b) for b in batch.bodies[ok]], dtype=np.float64)
            info = self.archive.add(
                batch.params[ok],
                fitness[ok],
                meas,
                body=batch.bodies[ok].reshape(-1, 25),
            )
            counts["new"] = int((info["status"] == 2).sum())
            counts["improved"] = int((info["status"] == 1).sum())
            if batch.parent is not None:
                counts["migrations"] = count_migrations(
                    np.asarray(batch.origin)[ok],
                    np.asarray(batch.parent)[ok],
                    np.asarray(self.archive.index_of(meas), dtype=np.int64),
                    np.asarray(info["status"]) > 0,
                )
        self.generation += 1
        self.n_evaluations += len(batch)
        self.n_failed += counts["failed"]
        self._pending = None
        self._committed_rng = self.rng.bit_generator.state
        return counts

    # -- views ------------------------------------------------------------------------------
    def filled_cells(self) -> np.ndarray:
        """Sorted int indices of filled cells (row-major over (voxels, active))."""
        if self.archive is None:
            return np.zeros(0, dtype=np.int64)
        return np.sort(np.asarray(self.archive.data("index"), dtype=np.int64))

    @staticmethod
    def cell_measures(cells: np.ndarray) -> np.ndarray:
        """(n, 2) float64 (voxels, active) at the centre of each int cell index."""
        cells = np.asarray(cells, dtype=np.int64)
        return np.stack([cells // GRID_DIMS[1] + 1, cells % GRID_DIMS[1] + 1], axis=1).astype(
            np.float64
        )

    def elites(self) -> dict[str, np.ndarray]:
        """The map sorted by cell: index (M,), voxels, active (M,) int, fitness (M,),
        bodies (M, 5, 5) int8, params (M, P) float64."""
        return archive_elites(self.archive)

    def stats(self) -> dict[str, float]:
        """Coverage, filled cells, QD score (see QD_OFFSET), max and mean elite fitness."""
        if self.archive is None or self.archive.empty:
            return map_stats(np.zeros(0))
        d = self.archive.data(["index", "objective"])
        # summed in cell order, so the score does not depend on the store's internal order
        return map_stats(np.asarray(d["objective"])[np.argsort(d["index"])])

    # -- state ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bit for bit (as of the last completed tell)."""
        el = self.elites()
        return {
            "kind": "map_elites",
            "generation": self.generation,
            "n_evaluations": self.n_evaluations,
            "n_failed": self.n_failed,
            "rng": self._committed_rng,
            "solution_dim": -1 if self.archive is None else int(self.archive.solution_dim),
            "index": el["index"],
            "fitness": el["fitness"],
            "bodies": el["bodies"],
            "params": el["params"],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict()`; any pending ask is discarded."""
        if state.get("kind") != "map_elites":
            raise ValueError(f"not a MAP-Elites state (kind={state.get('kind')!r})")
        self.generation = int(state["generation"])
        self.n_evaluations = int(state["n_evaluations"])
        self.n_failed = int(state["n_failed"])
        self.rng.bit_generator.state = state["rng"]
        self._committed_rng = self.rng.bit_generator.state
        self._pending = None
        dim = int(state["solution_dim"])
        self.archive = None if dim < 0 else _make_archive(dim)
        index = np.asarray(state["index"], dtype=np.int64)
        if len(index):
            if self.archive is None:
                raise ValueError("state has elites but no solution_dim")
            order = np.argsort(index)
            self.archive.add(
                np.asarray(state["params"], dtype=np.float64)[order],
                np.asarray(state["fitness"], dtype=np.float64)[order],
                self.cell_measures(index[order]),
                body=np.asarray(state["bodies"], dtype=np.int8)[order].reshape(-1, 25),
            )
            got = np.sort(np.asarray(self.archive.data("index"), dtype=np.int64))
            if not np.array_equal(got, np.sort(index)):
                raise ValueError("state's elites do not map to their recorded cells")


def archive_elites(archive: Any) -> dict[str, np.ndarray]:
    """A GridArchive's elites sorted by cell index (see `MapElites.elites`)."""
    if archive is None or archive.empty:
        return {
            "index": np.zeros(0, np.int64),
            "voxels": np.zeros(0, np.int64),
            "active": np.zeros(0, np.int64),
            "fitness": np.zeros(0, np.float64),
            "bodies": np.zeros((0, 5, 5), np.int8),
            "params": np.zeros((0, 0 if archive is None else archive.solution_dim)),
        }
    d = archive.data()
    order = np.argsort(d["index"])
    index = np.asarray(d["index"], dtype=np.int64)[order]
    return {
        "index": index,
        "voxels": index // GRID_DIMS[1] + 1,
        "active": index % GRID_DIMS[1] + 1,
        "fitness": np.asarray(d["objective"], dtype=np.float64)[order],
        "bodies": np.asarray(d["body"], dtype=np.int8)[order].reshape(-1, 5, 5),
        "params": np.asarray(d["solution"], dtype=np.float64)[order],
    }


def map_stats(fitness: np.ndarray) -> dict[str, float]:
    """Coverage = filled / 625; QD score = sum(fitness - QD_OFFSET); max/mean of elite fitness."""
    fitness = np.asarray(fitness, dtype=np.float64)
    n = len(fitness)
    return {
        "filled": n,
        "coverage": n / N_CELLS,
        "qd_score": float(np.sum(fitness - QD_OFFSET)) if n else 0.0,
        "max_fitness": float(fitness.max()) if n else float("nan"),
        "mean_fitness": float(fitness.mean()) if n else float("nan"),
    }
