"""The serial work around a batched kernel call, compiled: actions in, rewards and COMs out.

Kept out of kernels.py so that an edit here does not recompile the physics (and nothing here
calls the kernels: numba's disk cache of a function is not renewed when a function it calls,
from another file, changes). Each function does the same floating-point operations in the same
order as the numpy code it replaces (no fastmath), so results are bit for bit those of the
per-robot Python it stands for; it exists because on a 2-thread step that Python was serial time
beside a parallel kernel of ~1.5 ms, and each compiled call costs a few us of dispatch.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy")
def set_goals(active, actions, n_act, ag_edge, ag_a0, ag_a1, ag_fac, n_ag, goal):
    """evogym's set_action + update_actuator_goals for the active robots.

    Actions are clipped to [0.6, 1.6] and |a| < 1e-8 set to 0 (EvoGymBase.step); an actuated
    edge's goal is (0 + a_i [+ a_j]) * (L0 / count), in actuator order.
    """
    for j in range(active.shape[0]):
        b = active[j]
        for i in range(n_act[b]):
            a = actions[b, i]
            if a < 0.6:
                a = 0.6
            if a > 1.6:
                a = 1.6
            if abs(a) < 1e-8:
                a = 0.0
            actions[b, i] = a
        for m in range(n_ag[b]):
            g = 0.0 + actions[b, ag_a0[b, m]]
            if ag_a1[b, m] >= 0:
                g = g + actions[b, ag_a1[b, m]]
            goal[b, ag_edge[b, m]] = g * ag_fac[b, m]


@njit(cache=True, error_model="numpy")
def fill_and_set_goals(robots, flat, actions, n_act, ag_edge, ag_a0, ag_a1, ag_fac, n_ag, goal):
    """Row robots[j] of `actions` gets the next n_act[robots[j]] values of `flat` (in order);
    then `set_goals` for those robots."""
    o = 0
    for j in range(robots.shape[0]):
        b = robots[j]
        for i in range(n_act[b]):
            actions[b, i] = flat[o + i]
        o += n_act[b]
    set_goals(robots, actions, n_act, ag_edge, ag_a0, ag_a1, ag_fac, n_ag, goal)


@njit(cache=True, inline="always", error_model="numpy")
def _move_on(b, n_steps, steps, com, com_now, time):
    """Robot b after an advance of n_steps: a stopped robot's COM stays stale from its last
    completed step (as evogym's); then its current COM and step count move on."""
    k = steps[b]
    if k < n_steps:
        last = com[b, k - 1] if k > 0 else com_now[b]
        for i in range(k, n_steps):
            com[b, i] = last
    com_now[b] = com[b, n_steps - 1]
    time[b] += k


@njit(cache=True, error_model="numpy")
def after_advance(active, n_steps, steps, com, com_now, time):
    """`_move_on` for each active robot."""
    for j in range(active.shape[0]):
        _move_on(active[j], n_steps, steps, com, com_now, time)


@njit(cache=True, error_model="numpy")
def finish_step(
    active, steps, com, com_now, time, unstable, goal_x, penalty, bonus, reward, goal, unst
):
    """`after_advance` for one env step, and each active robot's reward of it: COM delta,
    - penalty if it turned unstable, + bonus past goal_x (evogym's Walker / BridgeWalker)."""
    for j in range(active.shape[0]):
        b = active[j]
        before = com_now[b]
        _move_on(b, 1, steps, com, com_now, time)
        c2 = com[b, 0]
        r = c2 - before
        if unstable[b]:
            r -= penalty
        g = c2 > goal_x
        if g:
            r += bonus
        reward[b] = r
        goal[b] = g
        unst[b] = unstable[b]
