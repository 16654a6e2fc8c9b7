"""The serial work around a batched kernel call, compiled: actions in, rewards and COMs out.

Kept out of kernels.py so that an edit here does not recompile the physics. Each function does
the same floating-point operations in the same order as the numpy code it replaces (no fastmath),
so results are bit for bit those of the per-robot Python it stands for; it exists because on a
2-thread step that Python was serial time beside a parallel kernel of ~2 ms.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy")
def fill_actions(robots, flat, actions, n_act):
    """Row robots[j] of `actions` gets the next n_act[robots[j]] values of `flat` (in order)."""
    o = 0
    for j in range(robots.shape[0]):
        b = robots[j]
        for i in range(n_act[b]):
            actions[b, i] = flat[o + i]
        o += n_act[b]


@njit(cache=True, error_model="numpy")
def after_advance(active, n_steps, steps, com, com_now, time):
    """A stopped robot's COM stays stale from its last completed step (as evogym's); then each
    active robot's current COM and step count move on."""
    for j in range(active.shape[0]):
        b = active[j]
        k = steps[b]
        if k < n_steps:
            last = com[b, k - 1] if k > 0 else com_now[b]
            for i in range(k, n_steps):
                com[b, i] = last
        com_now[b] = com[b, n_steps - 1]
        time[b] += k


@njit(cache=True, error_model="numpy")
def step_rewards(active, com_before, com, unstable, goal_x, penalty, bonus, reward, goal, unst):
    """One env step's reward of each active robot: COM delta, - penalty if it turned unstable,
    + bonus past goal_x (evogym's Walker / BridgeWalker)."""
    for j in range(active.shape[0]):
        b = active[j]
        c2 = com[b, 0]
        r = c2 - com_before[b]
        if unstable[b]:
            r -= penalty
        g = c2 > goal_x
        if g:
            r += bonus
        reward[b] = r
        goal[b] = g
        unst[b] = unstable[b]
