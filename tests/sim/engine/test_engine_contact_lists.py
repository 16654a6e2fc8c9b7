"""The kernel's contact candidate lists are exact: every voxel pair whose AABBs overlap is listed.

The robots' self-contact pairs come from a Verlet list (`kernels.SELF_MARGIN`) and the soft
bridge's self-contact pairs from another (`kernels.VL_MARGIN`); both are reused over many updates.
After every env step the AABBs in `EngineBatch.boxes` are those of the step's last update, for
which the lists were valid: here every overlapping pair, found by brute force over all pairs,
must be in the lists, with the corner masks and the instability flag of the pair table.
Bit-for-bit agreement of whole trajectories is pinned in test_engine_fast.py.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from engine_parity_helpers import action, parity_bodies

from morphdistill.bodies import parse_body
from morphdistill.sim.engine import EngineBatch

# soft-heavy bodies that bang-bang control folds onto themselves (test_engine_termination)
FOLDING = ["43442/2.232/..333/...32/....2", "44242/32232/.2.2./443../2.422"]

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("evogym") is None, reason="evogym's world files are not installed"
)


def _overlapping(box: np.ndarray, voxels: np.ndarray) -> set[tuple[int, int]]:
    """Unordered pairs (in list order) of `voxels` whose AABBs overlap (touching counts)."""
    bx = box[voxels]
    apart = (bx[:, None, 0] > bx[None, :, 2]) | (bx[:, None, 2] < bx[None, :, 0])
    apart |= (bx[:, None, 1] > bx[None, :, 3]) | (bx[:, None, 3] < bx[None, :, 1])
    q, r = np.nonzero(np.triu(~apart, k=1))
    return {(int(voxels[i]), int(voxels[j])) for i, j in zip(q, r, strict=True)}


def _corner_mask(vox: np.ndarray, i: int, j: int) -> int:
    a, c = set(vox[i, :4].tolist()), set(vox[j, :4].tolist())
    lo = sum(1 << k for k in range(4) if vox[i, k] not in c)
    hi = sum(1 << (4 + k) for k in range(4) if vox[j, k] not in a)
    return lo | hi


def test_self_pair_table_matches_the_body(rng):
    sim = EngineBatch("Walker-v0", parity_bodies(n_random=4, seed=11))
    p = sim.packed
    for b in range(sim.n):
        rs = p.rs[b, : p.n_rs[b]]
        pairs = [(int(rs[q]), int(rs[r])) for q in range(rs.size) for r in range(q + 1, rs.size)]
        assert sim.n_sp[b] == len(pairs)
        for m, (i, j) in enumerate(pairs):
            assert tuple(sim.sp_v[b, m]) == (i, j)
            far = (
                abs(p.v_gx[b, i] - p.v_gx[b, j]) >= 1.001
                or abs(p.v_gy[b, i] - p.v_gy[b, j]) >= 1.001
            )
            assert sim.sp_mask[b, m] == _corner_mask(p.vox[b], i, j) | (int(far) << 8)


@pytest.mark.parametrize("env_id", ["Walker-v0", "BridgeWalker-v0"])
def test_lists_hold_every_overlapping_pair(env_id):
    bodies = parity_bodies(n_random=4, seed=5) + [parse_body(x) for x in FOLDING]
    sim = EngineBatch(env_id, bodies)
    p = sim.packed
    rebuilt = 0
    checked_bridge = 0
    first = [set() for _ in range(sim.n)]
    new_pairs = 0
    for t in range(60):
        before = sim.sl_ref.copy()
        res = sim.step([action("rand", b, int(sim.n_actuators[b]), t) for b in range(sim.n)])
        if t > 0:
            rebuilt += int((sim.sl_ref != before).any(axis=(1, 2)).sum())
        for b in range(sim.n):
            if res.unstable[b]:
                continue  # stopped before the update's end: boxes of a half-done update
            box = sim.boxes[b]
            listed = {tuple(x) for x in sim.sl_pv[b, : sim.sl_n[b]].tolist()}
            now = _overlapping(box, p.rs[b, : p.n_rs[b]])
            assert now <= listed
            if t == 0:
                first[b] = now
            new_pairs += len(now - first[b])
            for w in range(sim.sl_n[b]):
                i, j = (int(x) for x in sim.sl_pv[b, w])
                m = next(m for m in range(sim.n_sp[b]) if tuple(sim.sp_v[b, m]) == (i, j))
                assert sim.sl_pm[b, w] == sim.sp_mask[b, m]
            if p.any_moving[b] and sim.vl_meta[b, 0] == 1:
                ts = p.ts[b, : p.n_ts[b]]
                rel = set(ts[p.t_relevant[b, : p.n_ts[b]]].tolist())
                want = {pair for pair in _overlapping(box, ts) if pair[0] in rel or pair[1] in rel}
                got = sim.vl_pv[b, : sim.vl_meta[b, 2]].tolist()
                unordered = {tuple(sorted(x)) for x in got}
                assert {tuple(sorted(x)) for x in want} <= unordered
                for w, (i, j) in enumerate(got):
                    assert sim.vl_pm[b, w] == _corner_mask(p.vox[b], i, j)
                checked_bridge += 1
    # the robots' lists were rebuilt during the run, and pairs came into contact after the start
    assert rebuilt > 0 and new_pairs > 0, (rebuilt, new_pairs)
    if env_id == "BridgeWalker-v0":
        assert checked_bridge > 0
