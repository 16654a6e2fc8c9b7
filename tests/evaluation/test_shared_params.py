"""Items that share a controller share one parameter row in the work items sent to workers."""

from __future__ import annotations

import numpy as np

from morphdistill.bodies import named_body
from morphdistill.controllers import n_params
from morphdistill.evaluation import evaluate
from morphdistill.evaluation.evaluate import _groups
from morphdistill.evaluation.executors import SerialExecutor


class _Capture(SerialExecutor):
    """Serial, but keeps the work items and claims 2 workers (so evaluate makes several chunks)."""

    workers = 2

    def __init__(self) -> None:
        self.items = []

    def run(self, fn, items):
        self.items.extend(items)
        return super().run(fn, items)


def test_pool_items_go_largest_body_first_and_cover_every_body_once():
    bodies = [named_body(n) for n in ("worm", "block", "biped", "triped", "worm")]
    sizes = [int(np.count_nonzero(b)) for b in bodies]
    for size in (1, 2, 3):
        groups = _groups(bodies, size, 2)
        flat = [b for g in groups for b in g]
        assert sorted(flat) == list(range(len(bodies)))
        assert all(len(g) == size for g in groups[:-1])
        assert [sizes[b] for b in flat] == sorted(sizes, reverse=True)
    # one worker: one chunk in the caller's order
    assert _groups(bodies, len(bodies), 1) == [list(range(len(bodies)))]


def test_one_student_on_many_bodies_travels_once_per_chunk():
    bodies = [named_body(n) for n in ("biped", "worm", "triped", "block", "biped", "worm")]
    student = np.random.default_rng(0).normal(0.0, 0.5, n_params("global_fc"))
    other = student + 0.01
    params = np.stack([student, student, other, student, other, student])
    ex = _Capture()
    res = evaluate("walker", bodies, params, repeats=3, seed=4, executor=ex, max_decisions=3)
    assert len(ex.items) > 1
    for chunk in ex.items:
        assert chunk.params.shape[1] == n_params("global_fc")
        assert len(chunk.params) == len(np.unique(chunk.params, axis=0))  # each row once
        assert len(chunk.which) == len(chunk.bodies)
    # item (b, r) of the chunks is controller params[b], body bodies[b] (the pool's order:
    # largest bodies first)
    order = [b for group in _groups(bodies, 1, 2) for b in group]
    assert sorted(order) == list(range(len(bodies)))
    got = np.concatenate([c.params[c.which] for c in ex.items])
    np.testing.assert_array_equal(got, np.repeat(params[order], 3, axis=0))
    got_bodies = np.concatenate([c.bodies for c in ex.items])
    np.testing.assert_array_equal(got_bodies, np.repeat(np.stack(bodies)[order], 3, axis=0))
    # the same returns as all items in one chunk
    assert not np.array_equal(res.returns[0], res.returns[2])  # the controllers differ
    single = evaluate("walker", bodies, params, repeats=3, seed=4, max_decisions=3)
    np.testing.assert_array_equal(res.returns, single.returns)


def test_global_fc_policy_reads_its_item_rows_bit_for_bit_as_a_fresh_gather():
    from morphdistill.controllers import global_fc_forward
    from morphdistill.evaluation.policies import GlobalFCPolicy

    rng = np.random.default_rng(5)
    table = rng.normal(0, 0.5, (3, n_params("global_fc")))
    which = np.array([2, 0, 0, 1, 2, 1, 0])
    obs = rng.normal(0, 1, (which.size, 201))
    shared = GlobalFCPolicy(table, which)
    plain = GlobalFCPolicy(table[which])
    for rows in (np.arange(which.size), np.array([0, 3, 6]), np.array([4])):
        want = global_fc_forward(table[which[rows]], obs[rows])
        for policy in (shared, plain):
            got = policy(rows, obs[rows])
            assert got.tobytes() == want.tobytes()
