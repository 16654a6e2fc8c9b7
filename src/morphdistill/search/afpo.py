"""Age-Fitness Pareto Optimisation, as in the authors' code (docs/paper-facts.md, section 7.1).

Population 16; objectives fitness (max) and age (min). Each generation every individual makes one
mutated child (it inherits the parent's age), `n_random` newcomers of age 0 join, all unevaluated
ones are evaluated, and 16 survivors are chosen:

* an individual's level is the *number* of individuals dominating it (B dominates A if
  B.fitness >= A.fitness and B.age <= A.age; exact ties go to the later one in the age-sorted
  order);
* the population is sorted by level, then fitness (descending), then age (ascending);
* levels 0, 1, 2, ... are added whole while they fit; the first level that does not fit gives its
  first member, then rank-biased random picks: rank i (1 <= i < L) is chosen when
  log(i)/log(L) <= u < log(i+1)/log(L), u ~ U[0, 1), duplicates skipped;
* every survivor's age grows by 1.

With fixed bodies (one or several, evaluated jointly) only the controller mutates: N(0, 0.1) on
every weight. Without fixed bodies the genome carries a body, and a child is a body mutation or a
controller mutation with probability 0.5 each. `init_params` (finetuning) gives every initial
individual, and every newcomer, the same starting controller, as the authors' code did.

Failed evaluations (NaN) count as -inf fitness in selection.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from morphdistill.bodies import mutate_body, random_body
from morphdistill.search.map_elites import (
    Genomes,
    InitParamsFn,
    default_init_params,
    mutate_controller,
)


@dataclass(frozen=True)
class AfpoParams:
    """AFPO hyper-parameters (the paper's values by default).

    Attributes:
        population: survivors per generation (the authors' `--nr_parents`).
        n_random: random newcomers (age 0) per generation.
        body_mutation_prob: chance of a body mutation when bodies evolve (ignored for fixed bodies).
        sigma: standard deviation of the Gaussian added to every weight.
        voxel_mutation_rate: per-voxel material change probability of a body mutation.
        controller: controller kind.
    """

    population: int = 16
    n_random: int = 1
    body_mutation_prob: float = 0.5
    sigma: float = 0.1
    voxel_mutation_rate: float = 0.1
    controller: str = "global_fc"

    def __post_init__(self) -> None:
        if self.population < 1:
            raise ValueError(f"population must be >= 1; got {self.population}")
        if self.n_random < 0:
            raise ValueError(f"n_random must be >= 0; got {self.n_random}")


def _fit(f: float) -> float:
    return -math.inf if math.isnan(f) else f


def dominators(fitness: Sequence[float], age: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Number of dominators of each individual, following the authors' loop exactly.

    Individuals are visited in a stable age-ascending order. A is dominated by B (B != A) if
    B.fitness >= A.fitness and B.age <= A.age, unless A is already recorded as dominating B (so two
    identical individuals never dominate each other; the earlier-visited one loses).

    Args:
        fitness: (n,) float, NaN treated as -inf.
        age: (n,) int.

    Returns:
        level: (n,) int, number of dominators (the "pareto level"), in input order.
        visit: (n,) int, the age-sorted visiting order (input indices).
    """
    f = [_fit(float(x)) for x in fitness]
    a = [int(x) for x in age]
    n = len(f)
    visit = sorted(range(n), key=lambda i: a[i])
    dominated_by: list[set[int]] = [set() for _ in range(n)]
    for i in visit:
        for j in visit:
            if j != i and f[j] >= f[i] and a[j] <= a[i] and i not in dominated_by[j]:
                dominated_by[i].add(j)
    return np.array([len(d) for d in dominated_by], dtype=np.int64), np.array(visit, np.int64)


def sort_by_objectives(
    fitness: Sequence[float], age: Sequence[int], level: Sequence[int], order: Sequence[int]
) -> list[int]:
    """Stable sorts as the authors did: age asc, then fitness desc, then level asc.

    `order` is the starting order (the age-sorted visiting order of `dominators`).
    """
    f = [_fit(float(x)) for x in fitness]
    out = sorted(order, key=lambda i: age[i])
    out = sorted(out, key=lambda i: f[i], reverse=True)
    return sorted(out, key=lambda i: level[i])


def select_survivors(
    fitness: Sequence[float], age: Sequence[int], n: int, rng: np.random.Generator
) -> list[int]:
    """The authors' fill-by-level selection; returns indices of the n survivors, in order.

    Args:
        fitness: (m,) float, m >= n.
        age: (m,) int.
        n: number of survivors.
        rng: draws the rank-biased picks (one U[0, 1) per attempt).
    """
    if len(fitness) < n:
        raise ValueError(f"need at least {n} individuals to select {n}; got {len(fitness)}")
    level, visit = dominators(fitness, age)
    ranked = sort_by_objectives(fitness, age, level, visit)
    chosen: list[int] = []
    taken: set[int] = set()
    lvl = 0
    while len(chosen) < n:
        this_level = [i for i in ranked if level[i] == lvl]
        if this_level:
            if n - len(chosen) >= len(this_level):
                chosen += this_level
                taken.update(this_level)
            else:
                chosen.append(this_level[0])
                taken.add(this_level[0])
                log_len = math.log(len(this_level))
                while len(chosen) < n:
                    u = rng.random()
                    for r in range(1, len(this_level)):
                        lo, hi = math.log(r) / log_len, math.log(r + 1) / log_len
                        if lo <= u < hi and this_level[r] not in taken:
                            chosen.append(this_level[r])
                            taken.add(this_level[r])
        lvl += 1
    return chosen


@dataclass
class Population:
    """The current population (arrays in survivor order).

    Attributes:
        bodies: (n, 5, 5) int8, or None when the bodies are fixed.
        params: (n, P) float64.
        fitness: (n,) float64 (NaN: failed).
        age: (n,) int64.
        ids: (n,) int64 unique ids; parent: (n,) int64 parent id or -1.
        detail: (n, K) float64 fitness on each fixed body (K = 1 without fixed bodies).
    """

    bodies: np.ndarray | None
    params: np.ndarray
    fitness: np.ndarray
    age: np.ndarray
    ids: np.ndarray
    parent: np.ndarray
    detail: np.ndarray


class Afpo:
    """AFPO over controllers (and bodies, unless fixed); ask/tell, state in `state_dict()`.

    The first `ask()` returns the initial population; later ones return one child per individual
    then the newcomers. `tell(fitness)` takes (B,) joint fitness, or (B, K) per-body fitness along
    with `joint` to reduce it.

    Args:
        params: hyper-parameters.
        seed: seed of the searcher's generator.
        fixed_bodies: (K, 5, 5) int8 bodies every controller is evaluated on, or None to evolve
            bodies too.
        init_params: controller initialiser for random individuals; ignored if `start_params`.
        start_params: (P,) float64 controller every initial individual and newcomer starts from.
    """

    def __init__(
        self,
        params: AfpoParams | None = None,
        seed: int | np.random.SeedSequence = 0,
        fixed_bodies: np.ndarray | None = None,
        init_params: InitParamsFn | None = None,
        start_params: np.ndarray | None = None,
        joint: str = "min",
    ) -> None:
        self.params = params or AfpoParams()
        self.joint = joint  # how `tell_items` combines a genome's per-body fitness
        self.rng = np.random.default_rng(seed)
        self.fixed_bodies = None if fixed_bodies is None else np.asarray(fixed_bodies, np.int8)
        if self.fixed_bodies is not None and self.fixed_bodies.ndim == 2:
            self.fixed_bodies = self.fixed_bodies[None]
        self.start_params = None if start_params is None else np.asarray(start_params, np.float64)
        self._init_params = init_params or default_init_params(self.params.controller)
        self.pop: Population | None = None
        self.generation = 0
        self.n_evaluations = 0
        self.n_failed = 0
        self.next_id = 0
        self.best_ever = -math.inf
        self._pending: dict[str, Any] | None = None
        self._committed = self._snapshot_counters()

    def _snapshot_counters(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state, "next_id": self.next_id}

    # -- genomes ----------------------------------------------------------------------------
    def _newcomer(self) -> tuple[np.ndarray | None, np.ndarray]:
        body = None if self.fixed_bodies is not None else random_body(self.rng)
        if self.start_params is not None:
            return body, self.start_params.copy()
        return body, np.asarray(self._init_params(self.rng), np.float64)

    def _child(self, body: np.ndarray | None, params: np.ndarray) -> tuple[Any, np.ndarray]:
        p = self.params
        # The authors draw the coin even for fixed bodies (then always mutate the brain).
        coin = self.rng.random()
        if body is not None and coin < p.body_mutation_prob:
            return mutate_body(body, self.rng, p.voxel_mutation_rate), params.copy()
        return (None if body is None else body.copy()), mutate_controller(params, self.rng, p.sigma)

    @property
    def n_bodies(self) -> int:
        """K, the number of bodies each genome is evaluated on."""
        return 1 if self.fixed_bodies is None else len(self.fixed_bodies)

    # -- ask / tell -------------------------------------------------------------------------
    def ask(self) -> Genomes:
        """Genomes to evaluate. With fixed bodies, `bodies` holds the first fixed body for every
        genome; use `eval_items()` to get the (genome x body) list for joint evaluation."""
        self.rng.bit_generator.state = self._committed["rng"]
        self.next_id = self._committed["next_id"]
        n_new = self.params.population if self.pop is None else self.params.n_random
        bodies: list[Any] = []
        params: list[np.ndarray] = []
        age: list[int] = []
        parent: list[int] = []
        origin: list[str] = []
        if self.pop is not None:
            for i in range(len(self.pop.params)):
                b = None if self.pop.bodies is None else self.pop.bodies[i]
                cb, cp = self._child(b, self.pop.params[i])
                bodies.append(cb)
                params.append(cp)
                age.append(int(self.pop.age[i]))
                parent.append(int(self.pop.ids[i]))
                origin.append("controller" if cb is None or np.array_equal(cb, b) else "body")
        for _ in range(n_new):
            b, p = self._newcomer()
            bodies.append(b)
            params.append(p)
            age.append(0)
            parent.append(-1)
            origin.append("init" if self.start_params is not None else "random")
        ids = list(range(self.next_id, self.next_id + len(params)))
        self.next_id += len(params)
        body_arr = None if self.fixed_bodies is not None else np.stack(bodies).astype(np.int8)
        self._pending = {
            "bodies": body_arr,
            "params": np.stack(params),
            "age": np.array(age, np.int64),
            "ids": np.array(ids, np.int64),
            "parent": np.array(parent, np.int64),
        }
        shown = (
            body_arr
            if body_arr is not None
            else np.repeat(self.fixed_bodies[:1], len(params), axis=0)
        )
        return Genomes(shown, self._pending["params"], tuple(origin), self._pending["parent"])

    def eval_items(self, batch: Genomes) -> tuple[np.ndarray, np.ndarray]:
        """(B*K, 5, 5) bodies and (B*K, P) params: genome i on body k is item i*K + k."""
        if self.fixed_bodies is None:
            return batch.bodies, batch.params
        k = len(self.fixed_bodies)
        bodies = np.tile(self.fixed_bodies, (len(batch), 1, 1))
        return bodies, np.repeat(batch.params, k, axis=0)

    @property
    def n_params(self) -> int:
        """P, the length of a genome's controller parameters."""
        return len(self._init_params(np.random.default_rng(0)))

    def ask_items(self) -> tuple[np.ndarray, np.ndarray]:
        """The shape every searcher asks in: the (n, 5, 5) bodies and (n, P) params to evaluate
        this generation (`eval_items` of `ask`: genome i on body k is item i*K + k)."""
        return self.eval_items(self.ask())

    def tell_items(self, fitness: np.ndarray) -> dict[str, float]:
        """The shape every searcher is told in: fitness (n,) of `ask_items`' items in order,
        combined per genome with this searcher's `joint`."""
        fit = np.asarray(fitness, dtype=np.float64)
        return self.tell(fit.reshape(-1, self.n_bodies), self.joint)

    def tell(self, fitness: np.ndarray, joint: str = "min") -> dict[str, float]:
        """Select the next population from the current one plus the asked genomes.

        Args:
            fitness: (B,) joint fitness, or (B, K) per body (reduced with `joint`: min, mean, max).
        """
        if self._pending is None:
            raise RuntimeError("tell() without a pending ask(); call ask() first")
        new = self._pending
        b = len(new["params"])
        fit = np.asarray(fitness, dtype=np.float64)
        if fit.ndim == 1:
            fit = fit[:, None]
        if fit.shape[0] != b:
            raise ValueError(f"fitness must have {b} rows (one per asked genome); got {fit.shape}")
        joint_fit = _reduce(fit, joint)
        if self.pop is None:
            # Generation 0: the initial population is evaluated, ranked, not selected or aged.
            level, visit = dominators(joint_fit, new["age"])
            order = sort_by_objectives(joint_fit, new["age"], level, visit)
            allp = {**new, "fitness": joint_fit, "detail": fit}
            keep = order
            age_inc = 0
        else:
            allp = {
                "bodies": None
                if self.pop.bodies is None
                else np.concatenate([self.pop.bodies, new["bodies"]]),
                "params": np.concatenate([self.pop.params, new["params"]]),
                "age": np.concatenate([self.pop.age, new["age"]]),
                "ids": np.concatenate([self.pop.ids, new["ids"]]),
                "parent": np.concatenate([self.pop.parent, new["parent"]]),
                "fitness": np.concatenate([self.pop.fitness, joint_fit]),
                "detail": np.concatenate([self.pop.detail, fit]),
            }
            keep = select_survivors(allp["fitness"], allp["age"], self.params.population, self.rng)
            age_inc = 1
        keep = np.asarray(keep, dtype=np.int64)
        self.pop = Population(
            bodies=None if allp["bodies"] is None else allp["bodies"][keep],
            params=allp["params"][keep],
            fitness=allp["fitness"][keep],
            age=allp["age"][keep] + age_inc,
            ids=allp["ids"][keep],
            parent=allp["parent"][keep],
            detail=allp["detail"][keep],
        )
        failed = int(np.isnan(joint_fit).sum())
        finite = joint_fit[np.isfinite(joint_fit)]
        if len(finite):
            self.best_ever = max(self.best_ever, float(finite.max()))
        self.generation += 1
        self.n_evaluations += b * self.n_bodies
        self.n_failed += failed
        self._pending = None
        self._committed = self._snapshot_counters()
        return {"failed": failed}

    def stats(self) -> dict[str, float]:
        """Max and mean fitness of the population, best fitness ever seen."""
        if self.pop is None:
            return {"max_fitness": math.nan, "mean_fitness": math.nan, "best_ever": math.nan}
        f = self.pop.fitness[np.isfinite(self.pop.fitness)]
        return {
            "max_fitness": float(f.max()) if len(f) else math.nan,
            "mean_fitness": float(f.mean()) if len(f) else math.nan,
            "best_ever": self.best_ever if self.best_ever > -math.inf else math.nan,
        }

    def best(self) -> tuple[np.ndarray | None, np.ndarray, float]:
        """(body or None, params, fitness) of the fittest individual of the population."""
        if self.pop is None:
            raise RuntimeError("no population yet")
        f = np.where(np.isnan(self.pop.fitness), -np.inf, self.pop.fitness)
        i = int(np.argmax(f))
        body = None if self.pop.bodies is None else self.pop.bodies[i]
        return body, self.pop.params[i], float(self.pop.fitness[i])

    # -- state ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bit for bit (as of the last completed tell)."""
        st: dict[str, Any] = {
            "kind": "afpo",
            "generation": self.generation,
            "n_evaluations": self.n_evaluations,
            "n_failed": self.n_failed,
            "rng": self._committed["rng"],
            "next_id": self._committed["next_id"],
            "best_ever": self.best_ever,
            "has_pop": self.pop is not None,
        }
        if self.pop is not None:
            st.update(
                params=self.pop.params,
                fitness=self.pop.fitness,
                age=self.pop.age,
                ids=self.pop.ids,
                parent=self.pop.parent,
                detail=self.pop.detail,
                has_bodies=self.pop.bodies is not None,
            )
            if self.pop.bodies is not None:
                st["bodies"] = self.pop.bodies
        return st

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict()`; any pending ask is discarded."""
        if state.get("kind") != "afpo":
            raise ValueError(f"not an AFPO state (kind={state.get('kind')!r})")
        self.generation = int(state["generation"])
        self.n_evaluations = int(state["n_evaluations"])
        self.n_failed = int(state["n_failed"])
        self.rng.bit_generator.state = state["rng"]
        self.next_id = int(state["next_id"])
        self.best_ever = float(state["best_ever"])
        self._committed = self._snapshot_counters()
        self._pending = None
        if not state["has_pop"]:
            self.pop = None
            return
        self.pop = Population(
            bodies=np.asarray(state["bodies"], np.int8) if state["has_bodies"] else None,
            params=np.asarray(state["params"], np.float64),
            fitness=np.asarray(state["fitness"], np.float64),
            age=np.asarray(state["age"], np.int64),
            ids=np.asarray(state["ids"], np.int64),
            parent=np.asarray(state["parent"], np.int64),
            detail=np.asarray(state["detail"], np.float64),
        )


def _reduce(fit: np.ndarray, how: str) -> np.ndarray:
    """(B, K) -> (B,) by min/mean/max; NaN if any body failed."""
    if fit.shape[1] == 1:
        return fit[:, 0].copy()
    try:
        from morphdistill.evaluation import joint_fitness
    except ImportError:  # pragma: no cover - the evaluation package is part of the install
        joint_fitness = None
    if joint_fitness is not None:
        return np.asarray(joint_fitness(fit, how=how), dtype=np.float64)
    fns: dict[str, Callable[..., np.ndarray]] = {"min": np.min, "mean": np.mean, "max": np.max}
    if how not in fns:
        raise ValueError(f"joint must be one of min, mean, max; got {how!r}")
    return fns[how](fit, axis=1)
