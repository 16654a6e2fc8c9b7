"""The batched engine: evogym 2.0.0's physics, ported to numba and batched over robots.

A literal float64 port of evogym's C++ simulator (`evogym/simulator/SimulatorCPP`, "v2.2.5"):
the mesh builder (`builder`), one physics update in evogym's order (`kernels`), 30 updates per
env step, with exactly pruned static terrain and an exact column broadphase (`layout`). Worlds are
read from the installed evogym package's json files (`world`). See docs/engine.md.

evogym is Copyright (c) 2022 jagdeepsb (Jagdeep Bhatia, Holly Jackson, Yunsheng Tian, Jie Xu,
Wojciech Matusik) and is released under the MIT License; its copyright and permission notice is
kept in LICENSE-evogym next to this file and applies to the ported parts.
"""

from morphdistill.sim.engine.batch import EngineBatch

__all__ = ["EngineBatch"]
