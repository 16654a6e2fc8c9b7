"""Free fall (no terrain): the engine's update is bit-identical to evogym's (springs, constants,
actuators, RK4, clamps) when no contact forces are summed. Bodies with corner-only contacts have
duplicated corner points that touch at rest; their contact forces are summed in another order
than evogym's tree traversal, so they agree to the last bits only."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
from engine_parity_helpers import action, parity_bodies

from morphdistill.sim.engine import EngineBatch
from morphdistill.sim.engine.world import build_free_fall


@pytest.mark.evogym
def test_free_fall_bit_identical():
    with contextlib.redirect_stdout(io.StringIO()):
        import evogym
        from evogym import EvoSim, EvoWorld
        from evogym.simulator_cpp import Sim

    bodies = parity_bodies(n_random=4, seed=7)
    batch = EngineBatch("free-fall", bodies, _meshes=[build_free_fall(b) for b in bodies])
    for b, body in enumerate(bodies):
        world = EvoWorld()
        world.add_from_array("robot", body, 1, 1, connections=evogym.get_full_connectivity(body))
        with contextlib.redirect_stdout(io.StringIO()):
            sim = EvoSim(world)
        sim.reset()
        for t in range(5):
            a = action("osc", b, int(batch.n_actuators[b]), t)
            sim.set_action("robot", a)
            assert not sim.step()
            acts = [None] * batch.n
            acts[b] = a
            batch.step(acts)
            ref = np.asarray(Sim.object_pos_at_time(sim, sim.get_time(), "robot"))
            ref_v = np.asarray(Sim.object_vel_at_time(sim, sim.get_time(), "robot"))
            nr = ref.shape[1]
            pts = [tuple(p) for p in batch.packed.pos0[b, :nr]]
            if len(set(pts)) == nr:
                np.testing.assert_array_equal(batch.snap_pos[b, :nr].T, ref)
                np.testing.assert_array_equal(batch.snap_vel[b, :nr].T, ref_v)
            else:
                np.testing.assert_allclose(batch.snap_pos[b, :nr].T, ref, rtol=0, atol=1e-15)
                np.testing.assert_allclose(batch.snap_vel[b, :nr].T, ref_v, rtol=0, atol=1e-12)
