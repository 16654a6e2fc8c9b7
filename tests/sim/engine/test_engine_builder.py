"""The engine's mesh builder: evogym's ObjectCreator quirks, and (evogym) bit-exact parity."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
from engine_parity_helpers import CORNER_BODIES, make_env, parity_bodies

from morphdistill.bodies import parse_body, validate
from morphdistill.sim.engine.builder import (
    ACT_MAIN,
    RIGID_MAIN,
    SOFT_MAIN,
    build_mesh,
    full_connectivity,
)

ENV_IDS = ("Walker-v0", "BridgeWalker-v0")


def _robot_mesh(text: str):
    body = validate(parse_body(text)).astype(np.int64)
    return build_mesh([("robot", body, full_connectivity(body), (1, 1), True)])


def _edge(mesh, p, q):
    for e, (a, b) in enumerate(zip(mesh.edge_a, mesh.edge_b, strict=True)):
        if {a, b} == {p, q}:
            return e
    return None


def test_corner_only_contact_duplicates_the_point():
    mesh = _robot_mesh("...../...../333../3.3../33...")
    pts = [tuple(p) for p in mesh.pos]
    dups = [p for p in set(pts) if pts.count(p) == 2]
    assert len(dups) == 1 and len(pts) == 16
    i, j = [k for k, p in enumerate(pts) if p == dups[0]]
    assert _edge(mesh, i, j) is None  # two points at one place, not connected


def test_full_block_shares_all_corners():
    mesh = _robot_mesh("33333/33333/33333/33333/33333")
    assert mesh.pos.shape == (36, 2)
    assert len(mesh.edge_a) == 60 + 50
    np.testing.assert_array_equal(mesh.edge_l0[60:], np.sqrt(0.1 * 0.1 + 0.1 * 0.1))


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("3..../2....", SOFT_MAIN),  # actuator above soft: the later (soft) voxel wins
        ("2..../3....", ACT_MAIN),  # soft above actuator: actuator wins
        ("2..../1....", SOFT_MAIN),  # rigid never overwrites
        ("1..../1....", RIGID_MAIN),
    ],
)
def test_shared_edge_takes_the_later_non_rigid_material(text, expected):
    body = parse_body(text + "/...../...../.....")
    grid = np.asarray(body).astype(np.int64)
    mesh = build_mesh([("robot", grid, full_connectivity(grid), (1, 1), True)])
    top = mesh.objects[0].boxels[0]
    assert mesh.edge_k[top.e_bot] == expected


def test_surface_edges_point_outward():
    mesh = _robot_mesh("33333/3.3.3/33.33/3...3/33333")
    for bx in mesh.objects[0].boxels:
        cx, cy = mesh.pos[list(bx.points)].mean(axis=0)
        for e in bx.edges:
            if not mesh.edge_surface[e]:
                continue
            a, b = mesh.pos[mesh.edge_a[e]], mesh.pos[mesh.edge_b[e]]
            normal = np.array([-(b - a)[1], (b - a)[0]])
            assert normal @ ((a + b) / 2 - (cx, cy)) > 0


@pytest.mark.evogym
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_builder_bit_exact_against_evogym(env_id):
    from morphdistill.sim.engine.world import build_world

    bodies = parity_bodies(n_random=26, seed=101)
    assert len(bodies) >= 30
    n_dup = 0
    for body in bodies:
        env = make_env(env_id, body)
        raw = np.asarray(type(env.sim).__mro__[1].pos_at_time(env.sim, 0))  # C++: metres
        mesh = build_world(env_id, body)
        assert raw.shape == mesh.pos.T.shape
        np.testing.assert_array_equal(raw.T, mesh.pos)  # every point, in evogym's order, bit-exact
        robot = mesh.objects[0]
        with contextlib.redirect_stdout(io.StringIO()):
            act = env.get_actuator_indices("robot")
            n_robot = env.object_pos_at_time(0, "robot").shape[1]
        np.testing.assert_array_equal(act, [robot.boxels[j].grid_index for j in robot.actuators])
        assert n_robot == robot.max_point + 1
        pts = [tuple(p) for p in mesh.pos[: robot.max_point + 1]]
        n_dup += len(pts) != len(set(pts))
        env.close()
    assert n_dup >= len(CORNER_BODIES)  # the set exercises duplicated corner points
