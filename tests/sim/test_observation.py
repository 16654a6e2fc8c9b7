import numpy as np
import pytest

from morphdistill import bodies as B
from morphdistill.sim import observation as O

# (3,1) and (4,2) touch only at a corner; they join through the top row.
CORNER_CONTACT = "...../...../.333./.3.3./..33."
BODIES = ["biped", "worm", "triped", "block", "44.../33.../.1.22/.2323/11334", CORNER_CONTACT]


def _body(spec):
    return B.resolve_body(spec)


@pytest.mark.evogym
@pytest.mark.parametrize("spec", BODIES)
@pytest.mark.parametrize("env_id", ["Walker-v0", "BridgeWalker-v0"])
def test_body_at_rest_reads_zero_volume_and_velocity(spec, env_id):
    from morphdistill.sim.evogym_backend import EvogymBatch

    body = _body(spec)
    sim = EvogymBatch(env_id, [body])
    sim.reset()
    pos, vel = sim.robot_points(0)
    feats = O.cell_features(body, pos, vel)
    occ = body.ravel() != 0
    assert np.all(feats[occ, 5:] == 0.0) or np.abs(feats[occ, 5:]).max() < 1e-12
    onehot = np.zeros((25, 5))
    onehot[np.arange(25), body.ravel()] = 1
    assert np.array_equal(feats[:, :5], onehot)
    assert np.array_equal(feats[~occ], np.tile([1, 0, 0, 0, 0, 0, 0, 0], ((~occ).sum(), 1)))
    sim.close()


@pytest.mark.evogym
def test_corner_table_matches_evogym_points(rng):
    from morphdistill.sim.evogym_backend import EvogymBatch

    bodies = [B.random_body(rng) for _ in range(60)]
    # Corner-only diagonal contact: evogym duplicates the shared corner point.
    bodies.append(B.validate(B.parse_body(CORNER_CONTACT)))
    sim = EvogymBatch("Walker-v0", bodies)
    sim.reset()
    for b, body in enumerate(bodies):
        pos, _ = sim.robot_points(b)
        table = O.corner_table(body)
        assert table.max() + 1 == pos.shape[1]
        for cell in np.flatnonzero(body.ravel()):
            tl, tr, bl, br = table[cell]
            np.testing.assert_allclose(pos[:, tr] - pos[:, tl], [0.1, 0.0], atol=1e-12)
            np.testing.assert_allclose(pos[:, tl] - pos[:, bl], [0.0, 0.1], atol=1e-12)
            np.testing.assert_allclose(pos[:, br] - pos[:, bl], [0.1, 0.0], atol=1e-12)
    sim.close()


def test_corner_table_duplicates_corner_only_contacts():
    table = O.corner_table(B.parse_body(CORNER_CONTACT))
    # 7 voxels: 15 distinct lattice corners, plus one duplicate where (3,1) meets (4,2).
    assert table.max() + 1 == 16
    assert table[3 * 5 + 1, 3] != table[4 * 5 + 2, 0]


def test_features_of_a_deformed_voxel():
    body = B.parse_body("...../...../...../...../3....")
    # corners TL, TR, BL, BR of a voxel stretched to 0.2 wide, moving right at 1.0
    pos = np.array([[0.0, 0.2, 0.0, 0.2], [0.1, 0.1, 0.0, 0.0]])
    vel = np.array([[1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.4]])
    feats = O.cell_features(body, pos, vel)
    np.testing.assert_allclose(feats[20], [0, 0, 0, 1, 0, 1.0, 1.0, 0.1])


def test_time_signal_is_rectified_sine():
    ts = [O.time_signal(k) for k in range(50)]
    assert ts[0] == 0.0 and ts[25] == 0.0
    np.testing.assert_allclose(ts[12], np.sin(np.pi * 12 / 25))
    assert all(0.0 <= t < 1.0 for t in ts)


def test_token_and_local_views_agree_with_global(rng):
    body = B.resolve_body("44.../33.../.1.22/.2323/11334")
    obs = rng.normal(size=O.GLOBAL_SIZE)
    tokens = O.global_to_tokens(obs)
    assert tokens.shape == (25, 9)
    np.testing.assert_array_equal(tokens[:, :8].reshape(-1), obs[:-1])
    np.testing.assert_array_equal(tokens[:, 8], obs[-1])
    cells = O.active_cells(body)
    local = O.global_to_local(obs, cells)
    assert local.shape == (len(cells), 73)
    grid = obs[:-1].reshape(5, 5, 8)
    for i, cell in enumerate(cells):
        r, c = divmod(int(cell), 5)
        blocks = local[i, :-1].reshape(9, 8)
        for k, (dr, dc) in enumerate((a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < 5 and 0 <= cc < 5:
                np.testing.assert_array_equal(blocks[k], grid[rr, cc])
            else:
                np.testing.assert_array_equal(blocks[k], [1, 0, 0, 0, 0, 0, 0, 0])
        assert local[i, -1] == obs[-1]
    # batched token conversion
    assert O.global_to_tokens(np.stack([obs, obs])).shape == (2, 25, 9)
