import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from morphdistill import bodies as B

seeds = st.integers(min_value=0, max_value=2**32 - 1)


@given(seeds)
def test_random_bodies_are_valid_and_bottom_left(seed):
    body = B.random_body(np.random.default_rng(seed))
    B.validate(body, min_actuators=2)
    assert body.dtype == np.int8 and body.shape == (5, 5)
    assert body[-1].any() and body[:, 0].any()


@given(seeds)
@settings(max_examples=60)
def test_mutants_are_valid_differ_and_large_enough(seed):
    rng = np.random.default_rng(seed)
    parent = B.random_body(rng)
    child = B.mutate_body(parent, rng)
    B.validate(child, min_actuators=2)
    assert B.n_voxels(child) >= 5
    assert not np.array_equal(child, parent)
    assert child[-1].any() and child[:, 0].any()


@given(seeds, st.integers(0, 12))
@settings(max_examples=25)
def test_a_mutated_sample_is_that_many_mutations_of_a_sample(seed, k):
    body = B.mutated_sample(np.random.default_rng(seed), k)
    rng = np.random.default_rng(seed)
    expected = B.random_body(rng)
    for _ in range(k):
        expected = B.mutate_body(expected, rng)
    assert np.array_equal(body, expected)
    B.validate(body, min_actuators=2)


@given(seeds)
def test_descriptors_in_range(seed):
    body = B.random_body(np.random.default_rng(seed))
    voxels, active = B.descriptors(body)
    assert 1 <= voxels <= 25
    assert 2 <= active <= voxels


@given(st.lists(st.integers(0, 4), min_size=25, max_size=25))
def test_text_round_trip(cells):
    body = np.array(cells, dtype=np.int8).reshape(5, 5)
    text = B.format_body(body)
    assert np.array_equal(B.parse_body(text), body)
    assert np.array_equal(B.parse_body(text.replace(".", "0")), body)
    assert B.format_body(B.parse_body(text)) == text


@given(seeds)
@settings(max_examples=60)
def test_path_endpoints_and_one_voxel_steps(seed):
    rng = np.random.default_rng(seed)
    a, b = B.random_body(rng), B.random_body(rng)
    path = list(B.body_path(a, b, rng))
    assert np.array_equal(path[0], a)
    assert np.array_equal(path[-1], b)
    for body in path:
        assert B.is_valid(body)
    # Each step only moves cells toward b, never back; consecutive bodies differ.
    for prev, nxt in itertools.pairwise(path):
        changed = prev != nxt
        assert changed.any()
        assert np.all(nxt[changed] == b[changed])
        assert B.hamming(nxt, b) == B.hamming(prev, b) - int(changed.sum())


def test_path_yields_every_valid_single_voxel_step():
    a = B.named_body("worm")
    b = B.parse_body("...../...../...../44444/32123")
    path = list(B.body_path(a, b, np.random.default_rng(0)))
    # Material changes never disconnect, and b keeps >= 1 actuator: one voxel per step.
    assert len(path) == B.hamming(a, b) + 1
    assert all(B.hamming(p, q) == 1 for p, q in itertools.pairwise(path))


def test_path_is_seeded():
    a, b = B.named_body("block"), B.named_body("triped")
    p1 = list(B.body_path(a, b, np.random.default_rng(7)))
    p2 = list(B.body_path(a, b, np.random.default_rng(7)))
    assert all(np.array_equal(x, y) for x, y in zip(p1, p2, strict=True))


def test_named_bodies():
    expected = {"biped": (18, 18), "worm": (10, 10), "triped": (19, 19), "block": (25, 25)}
    for name, desc in expected.items():
        assert B.descriptors(B.named_body(name)) == desc
    assert B.format_body(B.named_body("biped")) == "...../33333/33333/33.33/33.33"


def test_hamming():
    a = B.named_body("block")
    assert B.hamming(a, a) == 0
    assert B.hamming(a, B.named_body("worm")) == 15


@pytest.mark.parametrize(
    ("body", "match"),
    [
        (np.zeros((4, 5)), r"must be 5x5.*got shape \(4, 5\)"),
        (np.full((5, 5), 7), r"material out of range: \[7\]"),
        (np.zeros((5, 5)), "body is empty"),
        (B.parse_body("33333/...../...../...../33333"), "not connected"),
        (B.parse_body("...../...../...../...../1122."), "too few actuators: 0"),
    ],
)
def test_validation_errors_name_the_problem(body, match):
    with pytest.raises(B.InvalidBodyError, match=match):
        B.validate(body)


def test_parse_errors():
    with pytest.raises(B.InvalidBodyError, match="5 rows of 5"):
        B.parse_body("333/333")
    with pytest.raises(B.InvalidBodyError, match=r"material out of range: \['x'\]"):
        B.parse_body("x..../...../...../...../33333")
    with pytest.raises(B.InvalidBodyError, match="unknown body name 'dog'"):
        B.resolve_body("dog")


def test_shift_bottom_left():
    body = B.parse_body("...../.33../.33../...../.....")
    assert B.format_body(B.shift_bottom_left(body)) == "...../...../...../33.../33..."


def test_largest_component_keeps_biggest():
    body = B.parse_body("33.../...../..333/..3../.....")
    assert B.format_body(B.largest_component(body)) == "...../...../..333/..3../....."


@pytest.mark.evogym
def test_connectivity_agrees_with_evogym():
    import evogym

    rng = np.random.default_rng(2024)
    for _ in range(1000):
        grid = rng.integers(0, 5, size=(5, 5))
        grid[rng.random((5, 5)) < 0.3] = 0
        assert B.is_connected(grid) == evogym.is_connected(grid), grid
