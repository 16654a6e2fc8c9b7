"""evogym worlds for the engine: the task's terrain read from evogym's own json sim_files.

The json files ship with the installed evogym package and are read from there at runtime (not
copied into this repository); the package is located without importing it, so its compiled part
is not needed. The object ordering and placement follow evogym 2.0.0's `EvoWorld` and
`EvoSim._init_world_items` (Copyright (c) 2022 jagdeepsb, MIT License).
"""

from __future__ import annotations

import importlib.util
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from morphdistill.sim.engine.builder import (
    CELL_ACT_H,
    CELL_ACT_V,
    Mesh,
    build_mesh,
    full_connectivity,
)
from morphdistill.sim.physics import BackendUnavailableError


@dataclass(frozen=True)
class EnvSpec:
    """What the engine needs to know of an evogym environment.

    Attributes:
        env_id: evogym id.
        world_file: json file under evogym's `envs/sim_files`.
        robot_pos: (x, y) voxel position of the robot's bottom-left cell.
        goal_x: the COM x (x0.1 units) past which the episode ends with +1, as evogym computes it.
    """

    env_id: str
    world_file: str
    robot_pos: tuple[int, int]
    goal_x: float


ENVS: dict[str, EnvSpec] = {
    "Walker-v0": EnvSpec("Walker-v0", "Walker-v0.json", (1, 1), 99 * 0.1),
    "BridgeWalker-v0": EnvSpec("BridgeWalker-v0", "BridgeWalker-v0.json", (2, 5), (60) * 0.1),
}


def env_spec(env_id: str) -> EnvSpec:
    """The engine's spec of `env_id`; raises ValueError naming the supported ids."""
    if env_id not in ENVS:
        raise ValueError(f"engine supports env_id in {sorted(ENVS)}; got {env_id!r}")
    return ENVS[env_id]


def sim_files_dir() -> Path:
    """evogym's `envs/sim_files` folder, found without importing evogym."""
    spec = importlib.util.find_spec("evogym")
    if spec is None or not spec.submodule_search_locations:
        raise BackendUnavailableError(
            "the engine reads its worlds from evogym's data files, but evogym is not installed; "
            "install evogym 2.0.0 (see the project's evogym build script)"
        )
    path = Path(next(iter(spec.submodule_search_locations))) / "envs" / "sim_files"
    if not path.is_dir():
        raise BackendUnavailableError(f"evogym is installed but has no world files at {path}")
    return path


def _json_objects(
    path: Path,
) -> list[tuple[str, np.ndarray, list[tuple[int, int]], tuple[int, int]]]:
    """Objects of a world json as `(name, structure, connections, pos)`, structure row 0 on top."""
    state = json.loads(path.read_text())
    gw = state["grid_width"]
    out = []
    for name, data in state["objects"].items():
        idx = data["indices"]
        xs = [i % gw for i in idx]
        ys = [i // gw for i in idx]
        x0, y0 = min(xs), min(ys)
        w, h = max(xs) - x0 + 1, max(ys) - y0 + 1
        grid = np.zeros((h, w), dtype=np.int64)  # evogym's obj.grid, row 0 at the bottom
        for i, t in zip(idx, data["types"], strict=True):
            grid[i // gw - y0, i % gw - x0] = t
        conns = []
        for i in idx:
            vx, vy = i % gw - x0, i // gw - y0
            for j in data["neighbors"][f"{i}"]:
                nx, ny = j % gw - x0, j // gw - y0
                conns.append(((h - 1 - vy) * w + vx, (h - 1 - ny) * w + nx))
        out.append((name, np.flipud(grid).copy(), conns, (x0, y0)))
    return out


def build_world(env_id: str, body: np.ndarray) -> Mesh:
    """evogym's mesh of `env_id` with `body` (5x5, row 0 on top) as the robot, fully connected."""
    spec = env_spec(env_id)
    path = sim_files_dir() / spec.world_file
    if not path.is_file():
        raise BackendUnavailableError(f"evogym's world file {path} is missing")
    body = np.asarray(body).astype(np.int64)
    items = [("robot", body, full_connectivity(body), spec.robot_pos)]
    items += _json_objects(path)

    def is_robot(grid: np.ndarray) -> bool:
        return bool(np.sum(grid == CELL_ACT_V) + np.sum(grid == CELL_ACT_H) > 0)

    ordered = sorted(((0 if is_robot(g) else 1), n) for n, g, _, _ in items)
    by_name = {n: (n, g, c, p) for n, g, c, p in items}
    objects = []
    for flag, name in ordered:
        n, g, c, p = by_name[name]
        objects.append((n, g, c, p, flag == 0))
    return build_mesh(objects)


def build_free_fall(body: np.ndarray, robot_pos: tuple[int, int] = (1, 1)) -> Mesh:
    """The robot alone (no terrain), as an evogym `EvoWorld` holding only the robot."""
    body = np.asarray(body).astype(np.int64)
    return build_mesh([("robot", body, full_connectivity(body), robot_pos, True)])
