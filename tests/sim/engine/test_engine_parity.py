"""The engine against real evogym: trajectories (b).

(b) max |position difference| <= 1e-12 (x0.1 units, i.e. metres) over 100 env steps, on the
    builder test's 34 bodies (the paper's 4, 4 with corner-only contacts, 26 sampled) x 2 tasks,
    noisy oscillating controllers; the episodes end at the same step, rewards agree to 1e-12,
    snapshot velocities to 1e-10. evogym runs in 2 worker processes.
"""

from __future__ import annotations

import numpy as np
import pytest
from engine_parity_helpers import engine_episodes, parity_bodies, run_evogym

pytestmark = pytest.mark.evogym

N_STEPS = 100
TOL = 1e-12
VEL_TOL = 1e-10  # velocities (evogym's snapshot `vel`, x0.1 units/s)


@pytest.mark.parametrize("env_id", ["Walker-v0", "BridgeWalker-v0"])
def test_trajectories_match_evogym(env_id):
    bodies = parity_bodies(n_random=26, seed=101)  # the builder test's set
    assert len(bodies) >= 30
    ctrl = [("osc", 300 + i) for i in range(len(bodies))]
    ref = run_evogym(
        [(env_id, b, k, s, N_STEPS, 0.0, True) for b, (k, s) in zip(bodies, ctrl, strict=True)]
    )
    eng = engine_episodes(env_id, bodies, ctrl, N_STEPS, record=True)
    worst = 0.0
    worst_v = 0.0
    for i, (r, e) in enumerate(zip(ref, eng, strict=True)):
        assert r["done"] == e["done"], (
            f"body {i}: evogym ended at {r['done']}, engine at {e['done']}"
        )
        assert r["pos"].shape == e["pos"].shape
        err = float(np.max(np.abs(r["pos"] - e["pos"])))
        worst = max(worst, err)
        assert err <= TOL, f"body {i}: max |dpos| {err:.3g} over {N_STEPS} steps"
        verr = float(np.max(np.abs(r["vel"] - e["vel"])))
        worst_v = max(worst_v, verr)
        assert verr <= VEL_TOL, f"body {i}: max |dvel| {verr:.3g} over {N_STEPS} steps"
        np.testing.assert_allclose(e["rewards"], r["rewards"], rtol=0, atol=TOL)
    print(
        f"{env_id}: worst |dpos| over {len(bodies)} bodies x {N_STEPS} steps = {worst:.3g}, "
        f"|dvel| = {worst_v:.3g}"
    )
