"""Mesh builder: a line-by-line port of evogym's `ObjectCreator::read_object_from_array`.

Ported from evogym 2.0.0 (`evogym/simulator/SimulatorCPP/ObjectCreator.cpp`, `SimObject.cpp`,
`Environment.cpp`), Copyright (c) 2022 jagdeepsb (Jagdeep Bhatia et al.), MIT License
(see LICENSE-evogym in this package).

Everything evogym's trajectories depend on is kept, quirks included:
- index 0 means "unset" (C++ `NULL`); indices are global over all objects, robot first;
- two voxels touching only at a corner, with no common connected cardinal neighbour, get two
  separate, unconnected points;
- point coordinates are `start.x + x * 0.1` and `max_y - y * 0.1`, exactly;
- main edges first in creation order, then the two diagonals per voxel (TR-BL, TL-BR);
- every main edge starts rigid and soft / actuator voxels overwrite their 4 sides in raster order,
  so a shared edge takes the material of the later non-rigid voxel;
- surface edges are re-oriented so that `(-dy, dx)` points outward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CELL_EMPTY, CELL_RIGID, CELL_SOFT, CELL_ACT_H, CELL_ACT_V, CELL_FIXED = 0, 1, 2, 3, 4, 5
TOP, BOT, LEFT, RIGHT, TOP_LEFT, TOP_RIGHT, BOT_LEFT, BOT_RIGHT = range(8)

CELL = 0.1
MASS = 1.0
RIGID_MAIN = 300000000.0 / 3.5
RIGID_DIAG = RIGID_MAIN / 2.0
ACT_MAIN = 300000000.0 / 5
ACT_DIAG = ACT_MAIN / 2.0
SOFT_MAIN = 300000000.0 / 6
SOFT_DIAG = SOFT_MAIN / 4.0


@dataclass
class Boxel:
    """One voxel of an object, as evogym's `Boxel` (indices are global; 0 = unset)."""

    cell_type: int
    grid_index: int
    neighbors: list[bool] = field(default_factory=lambda: [False] * 8)
    tl: int = 0
    tr: int = 0
    bl: int = 0
    br: int = 0
    e_top: int = 0
    e_bot: int = 0
    e_left: int = 0
    e_right: int = 0

    @property
    def points(self) -> tuple[int, int, int, int]:
        """Corners in evogym's `points` order: TL, TR, BR, BL."""
        return (self.tl, self.tr, self.br, self.bl)

    @property
    def edges(self) -> tuple[int, int, int, int]:
        """Sides in evogym's `edges` order: top, right, bottom, left."""
        return (self.e_top, self.e_right, self.e_bot, self.e_left)


@dataclass
class SimObject:
    """One object (connected component) of the world."""

    name: str
    is_robot: bool
    grid_w: int
    grid_h: int
    boxels: list[Boxel]
    min_point: int
    max_point: int
    surface_boxels: list[int]
    n_surface: int
    actuators: list[int] = field(default_factory=list)  # boxel indices, raster order


@dataclass
class Mesh:
    """All points, edges and objects of one world, in evogym's global order.

    Attributes:
        pos: (N, 2) float64 point positions in metres.
        fixed: (N,) bool.
        edge_a, edge_b: (E,) int64 endpoints (after surface re-orientation).
        edge_l0: (E,) float64 rest length L0.
        edge_k: (E,) float64 spring constant.
        edge_surface: (E,) bool, evogym's `isOnSurface`.
        objects: objects in creation order (robot first).
    """

    pos: np.ndarray
    fixed: np.ndarray
    edge_a: np.ndarray
    edge_b: np.ndarray
    edge_l0: np.ndarray
    edge_k: np.ndarray
    edge_surface: np.ndarray
    objects: list[SimObject]


class _Creator:
    """Accumulates points and edges over objects, as evogym's Environment + ObjectCreator."""

    def __init__(self) -> None:
        self.pos: list[tuple[float, float]] = []
        self.fixed: list[bool] = []
        self.ea: list[int] = []
        self.eb: list[int] = []
        self.l0: list[float] = []
        self.k: list[float] = []
        self.surface: list[bool] = []
        self.objects: list[SimObject] = []

    def _make_point(self, x: float, y: float) -> int:
        self.pos.append((x, y))
        self.fixed.append(False)
        return len(self.pos) - 1

    def _make_edge(self, a: int, b: int, length: float, k: float) -> int:
        self.ea.append(a)
        self.eb.append(b)
        self.l0.append(length)
        self.k.append(k)
        self.surface.append(False)
        return len(self.ea) - 1

    def add_object(
        self,
        name: str,
        grid: np.ndarray,
        connections: list[tuple[int, int]],
        init_pos: tuple[int, int],
        is_robot: bool,
    ) -> None:
        """Port of `read_object_from_array`. `grid` is (H, W), row 0 on top."""
        grid_h, grid_w = grid.shape
        local = [int(v) for v in grid.reshape(-1)]
        start_x = float(init_pos[0]) * CELL
        start_y = float(init_pos[1]) * CELL
        max_y = start_y + grid_h * CELL
        boxels = [Boxel(local[i], i) for i in range(grid_w * grid_h)]

        for c0, c1 in connections:
            i1, i2 = (c0, c1) if c0 <= c1 else (c1, c0)
            if abs(i1 - i2) == 1 and grid_w != 1:
                boxels[i1].neighbors[RIGHT] = True
                boxels[i2].neighbors[LEFT] = True
            if abs(i1 - i2) == grid_w:
                boxels[i1].neighbors[BOT] = True
                boxels[i2].neighbors[TOP] = True

        def at(x: int, y: int) -> Boxel:
            return boxels[y * grid_w + x]

        for y in range(grid_h):
            for x in range(grid_w):
                cur = at(x, y)
                if cur.cell_type == CELL_EMPTY:
                    continue
                nb = cur.neighbors
                top = at(x, y - 1) if nb[TOP] else None
                bot = at(x, y + 1) if nb[BOT] else None
                left = at(x - 1, y) if nb[LEFT] else None
                right = at(x + 1, y) if nb[RIGHT] else None
                tl = tr = bl = br = None
                if nb[TOP] and top.neighbors[LEFT]:
                    tl = at(x - 1, y - 1)
                if nb[LEFT] and left.neighbors[TOP]:
                    tl = at(x - 1, y - 1)
                if nb[TOP] and top.neighbors[RIGHT]:
                    tr = at(x + 1, y - 1)
                if nb[RIGHT] and right.neighbors[TOP]:
                    tr = at(x + 1, y - 1)
                if nb[BOT] and bot.neighbors[LEFT]:
                    bl = at(x - 1, y + 1)
                if nb[LEFT] and left.neighbors[BOT]:
                    bl = at(x - 1, y + 1)
                if nb[BOT] and bot.neighbors[RIGHT]:
                    br = at(x + 1, y + 1)
                if nb[RIGHT] and right.neighbors[BOT]:
                    br = at(x + 1, y + 1)
                if tl is not None:
                    nb[TOP_LEFT] = True
                if tr is not None:
                    nb[TOP_RIGHT] = True
                if bl is not None:
                    nb[BOT_LEFT] = True
                if br is not None:
                    nb[BOT_RIGHT] = True

                # corners; 0 means unset, as C++ NULL
                if top is not None and top.bl != 0:
                    cur.tl = top.bl
                if left is not None and left.tr != 0:
                    cur.tl = left.tr
                if tl is not None and tl.br != 0:
                    cur.tl = tl.br
                if cur.tl == 0:
                    cur.tl = self._make_point(start_x + x * CELL, max_y - y * CELL)

                if top is not None and top.br != 0:
                    cur.tr = top.br
                if right is not None and right.tl != 0:
                    cur.tr = right.tl
                if tr is not None and tr.bl != 0:
                    cur.tr = tr.bl
                if cur.tr == 0:
                    cur.tr = self._make_point(start_x + (x + 1) * CELL, max_y - y * CELL)

                if bot is not None and bot.tl != 0:
                    cur.bl = bot.tl
                if left is not None and left.br != 0:
                    cur.bl = left.br
                if bl is not None and bl.tr != 0:
                    cur.bl = bl.tr
                if cur.bl == 0:
                    cur.bl = self._make_point(start_x + x * CELL, max_y - (y + 1) * CELL)

                if bot is not None and bot.tr != 0:
                    cur.br = bot.tr
                if right is not None and right.bl != 0:
                    cur.br = right.bl
                if br is not None and br.tl != 0:
                    cur.br = br.tl
                if cur.br == 0:
                    cur.br = self._make_point(start_x + (x + 1) * CELL, max_y - (y + 1) * CELL)

                # sides
                if top is not None and top.e_bot != 0:
                    cur.e_top = top.e_bot
                if cur.e_top == 0:
                    cur.e_top = self._make_edge(cur.tl, cur.tr, abs(CELL), RIGID_MAIN)
                if bot is not None and bot.e_top != 0:
                    cur.e_bot = top.e_top  # evogym reads top->edge_top_index (never reached)
                if cur.e_bot == 0:
                    cur.e_bot = self._make_edge(cur.bl, cur.br, abs(CELL), RIGID_MAIN)
                if left is not None and left.e_right != 0:
                    cur.e_left = left.e_right
                if cur.e_left == 0:
                    cur.e_left = self._make_edge(cur.tl, cur.bl, abs(CELL), RIGID_MAIN)
                if right is not None and right.e_left != 0:
                    cur.e_right = right.e_left
                if cur.e_right == 0:
                    cur.e_right = self._make_edge(cur.tr, cur.br, abs(CELL), RIGID_MAIN)

        diag = float(np.sqrt(CELL * CELL + CELL * CELL))
        for y in range(grid_h):
            for x in range(grid_w):
                cur = at(x, y)
                t = cur.cell_type
                if t == CELL_EMPTY:
                    continue
                if t in (CELL_RIGID, CELL_FIXED):
                    kd = RIGID_DIAG
                else:
                    main = SOFT_MAIN if t == CELL_SOFT else ACT_MAIN
                    kd = SOFT_DIAG if t == CELL_SOFT else ACT_DIAG
                    for e in (cur.e_top, cur.e_bot, cur.e_left, cur.e_right):
                        self.k[e] = main
                self._make_edge(cur.tr, cur.bl, diag, kd)
                self._make_edge(cur.tl, cur.br, diag, kd)

        for b in boxels:
            if b.cell_type == CELL_FIXED:
                for p in (b.tl, b.tr, b.bl, b.br):
                    self.fixed[p] = True

        occupied = [b.grid_index for b in boxels if b.cell_type != CELL_EMPTY]
        if not occupied:
            raise ValueError(f"object {name!r} has no voxels")
        if not _single_component(boxels, grid_w, grid_h):
            raise ValueError(f"object {name!r} must be connected")

        obj_boxels = [b for b in boxels if b.cell_type != CELL_EMPTY]
        point_ids = [p for b in obj_boxels for p in b.points]
        obj = SimObject(
            name=name,
            is_robot=is_robot,
            grid_w=grid_w,
            grid_h=grid_h,
            boxels=obj_boxels,
            min_point=min(point_ids),
            max_point=max(point_ids),
            surface_boxels=[],
            n_surface=0,
        )
        self._compute_surface(obj)
        if is_robot:
            obj.actuators = [
                i for i, b in enumerate(obj_boxels) if b.cell_type in (CELL_ACT_H, CELL_ACT_V)
            ]
        self.objects.append(obj)

    def _compute_surface(self, obj: SimObject) -> None:
        directions: dict[int, int] = {}
        surface_boxels = []
        for i, b in enumerate(obj.boxels):
            free = False
            for side, e in ((TOP, b.e_top), (BOT, b.e_bot), (LEFT, b.e_left), (RIGHT, b.e_right)):
                if not b.neighbors[side]:
                    directions[e] = side
                    free = True
            if free:
                surface_boxels.append(i)
        refs = {TOP: (0.0, 1.0), BOT: (0.0, -1.0), LEFT: (-1.0, 0.0), RIGHT: (1.0, 0.0)}
        for e, side in directions.items():
            a, b = self.ea[e], self.eb[e]
            dx = self.pos[b][0] - self.pos[a][0]
            dy = self.pos[b][1] - self.pos[a][1]
            rx, ry = refs[side]
            if rx * -dy + ry * dx < 0:
                self.ea[e], self.eb[e] = b, a
            self.surface[e] = True
        obj.surface_boxels = surface_boxels
        obj.n_surface = len(surface_boxels)

    def mesh(self) -> Mesh:
        return Mesh(
            pos=np.array(self.pos, dtype=np.float64).reshape(-1, 2),
            fixed=np.array(self.fixed, dtype=bool),
            edge_a=np.array(self.ea, dtype=np.int64),
            edge_b=np.array(self.eb, dtype=np.int64),
            edge_l0=np.array(self.l0, dtype=np.float64),
            edge_k=np.array(self.k, dtype=np.float64),
            edge_surface=np.array(self.surface, dtype=bool),
            objects=self.objects,
        )


def _single_component(boxels: list[Boxel], w: int, h: int) -> bool:
    """evogym's flood fill over connected neighbours: only one component is allowed."""
    seen = set()
    start = next(b.grid_index for b in boxels if b.cell_type != CELL_EMPTY)
    stack = [start]
    while stack:
        i = stack.pop()
        if i in seen:
            continue
        seen.add(i)
        nb = boxels[i].neighbors
        if nb[TOP]:
            stack.append(i - w)
        if nb[BOT]:
            stack.append(i + w)
        if nb[LEFT]:
            stack.append(i - 1)
        if nb[RIGHT]:
            stack.append(i + 1)
    return len(seen) == sum(1 for b in boxels if b.cell_type != CELL_EMPTY)


def full_connectivity(grid: np.ndarray) -> list[tuple[int, int]]:
    """evogym's `get_full_connectivity`: every 4-adjacent occupied pair (row-major indices)."""
    h, w = grid.shape
    out = []
    for i in range(grid.size):
        x, y = i % w, i // w
        if grid[y, x] == 0:
            continue
        if x + 1 < w and grid[y, x + 1] != 0:
            out.append((i, i + 1))
        if y + 1 < h and grid[y + 1, x] != 0:
            out.append((i, i + w))
    return out


def build_mesh(
    objects: list[tuple[str, np.ndarray, list[tuple[int, int]], tuple[int, int], bool]],
) -> Mesh:
    """One world's mesh from `(name, grid, connections, init_pos, is_robot)`, in creation order."""
    creator = _Creator()
    for name, grid, conns, init_pos, is_robot in objects:
        creator.add_object(name, grid, conns, init_pos, is_robot)
    return creator.mesh()
