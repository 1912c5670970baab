"""Compiled (numba) WaterWorld step: pymunk's arithmetic and the engine's rules in two loops.

The engine integrates positions with pymunk (``p += v * dt``) and reads its contacts (disc against
disc, disc against wall capsule) to apply WaterWorld's rules. Everything pymunk computes for this
setup is a handful of IEEE double operations per body, so these loops do the same operations in
the same order (no fast-math, no fused multiply-add) and give the same bits:

- position: ``p + v * dt`` (pymunk adds a zero velocity bias first, which changes nothing);
- disc against disc: ``dx * dx + dy * dy < (r + r) * (r + r)``;
- disc against a wall capsule of radius T whose axis is the line ``x = w`` (or ``y = w``): the
  closest point of the axis differs from the centre along the axis by rounding only (about
  1e-12 px, squared far below half an ulp of the distance), so pymunk's test reduces exactly to
  ``(w - x) * (w - x) < (r + T) * (r + T)``.

The tests step both implementations side by side and require identical bits. Respawns (a catch, a
board reset) draw from each world's numpy generator and stay in Python between the two loops:
they are rare.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def agent_phase(
    bodies, actions, directions, acceleration, damping, dt, lo, hi, wall_lo, wall_hi,
    wall_reach2, catch_reach2, origin, creep_kind, kind_reward,
    caught, contact_position, contact_kind, reward, no_green,
):  # pragma: no cover - compiled
    """Steps 1-3 of a WaterWorld step for every world: thrust, agent move and clamp, catch test.

    Args:
        bodies (float64 [B, 1 + C, 4]): (x, y, vx, vy) global px of agent and creeps; updated.
        actions (int64 [B]): validated actions.
        directions (float64 [4, 2]): unit vector of each action.
        acceleration (float): velocity added per step by an action (px/s).
        damping (float): the agent's velocity factor per step.
        dt (float): seconds per step.
        lo (float64 [B, 2]): lowest centre coordinate per world and axis (global px).
        hi (float64 [B, 2]): highest centre coordinate per world and axis (global px).
        wall_lo (float64 [B, 2]): axis line of the low wall capsule per axis.
        wall_hi (float64 [B, 2]): axis line of the high wall capsule per axis.
        wall_reach2 (float): ``(r + T) * (r + T)``.
        catch_reach2 (float): ``(r + r) * (r + r)``.
        origin (float64 [B, 2]): each world's top-left corner.
        creep_kind (int64 [B, C]): kinds at the catch test.
        kind_reward (float64 [2]): reward of each kind.
        caught (bool [B, C], out): creep caught.
        contact_position (float64 [B, C, 2], out): creep centres at the catch test (local px).
        contact_kind (int64 [B, C], out): creep kinds at the catch test.
        reward (float64 [B], out): the step's reward.
        no_green (bool [B], out): the world has no green creep (before any respawn).

    Returns:
        int: the number of creeps caught in all worlds.
    """
    B = bodies.shape[0]
    C = bodies.shape[1] - 1
    catches = 0
    for b in range(B):
        a = actions[b]
        vx = bodies[b, 0, 2] + directions[a, 0] * acceleration
        vy = bodies[b, 0, 3] + directions[a, 1] * acceleration
        for axis in range(2):
            v = vx if axis == 0 else vy
            moved = bodies[b, 0, axis] + v * dt
            d_lo = wall_lo[b, axis] - moved
            d_hi = wall_hi[b, axis] - moved
            hit_hi = d_hi * d_hi < wall_reach2 or moved == hi[b, axis]
            hit_lo = d_lo * d_lo < wall_reach2 or moved == lo[b, axis]
            if hit_hi:
                bodies[b, 0, axis] = hi[b, axis]
            elif hit_lo:
                bodies[b, 0, axis] = lo[b, axis]
            else:
                bodies[b, 0, axis] = moved
            bodies[b, 0, 2 + axis] = 0.0 if (hit_hi or hit_lo) else v * damping
        ax = bodies[b, 0, 0]
        ay = bodies[b, 0, 1]
        total = 0.0
        green = False
        for c in range(C):
            cx = bodies[b, 1 + c, 0]
            cy = bodies[b, 1 + c, 1]
            dx = cx - ax
            dy = cy - ay
            hit = dx * dx + dy * dy < catch_reach2
            caught[b, c] = hit
            contact_position[b, c, 0] = cx - origin[b, 0]
            contact_position[b, c, 1] = cy - origin[b, 1]
            kind = creep_kind[b, c]
            contact_kind[b, c] = kind
            green = green or kind == 0
            if hit:
                total += kind_reward[kind]
                catches += 1
        reward[b] = total
        no_green[b] = not green
    return catches


@njit(cache=True)
def creep_phase(
    bodies, dt, lo, hi, wall_lo, wall_hi, wall_reach2, direction, speed, jitter,
):  # pragma: no cover - compiled
    """Step 4 of a WaterWorld step: the creeps move, and reflect off the walls.

    A creep that meets a wall is put on the bound and reflects: its direction is negated on that
    axis, scaled by 1 + j / 2 and renormalised.

    Args:
        bodies (float64 [B, 1 + C, 4]): updated in place (creep records only).
        dt (float): seconds per step.
        lo (float64 [B, 2]): as in :func:`agent_phase`.
        hi (float64 [B, 2]): as in :func:`agent_phase`.
        wall_lo (float64 [B, 2]): as in :func:`agent_phase`.
        wall_hi (float64 [B, 2]): as in :func:`agent_phase`.
        wall_reach2 (float): as in :func:`agent_phase`.
        direction (float64 [B, C, 2]): unit direction of each creep; updated where it bounced.
        speed (float64 [B, C]): speed of each creep (px/s).
        jitter (float64 [B, C]): each creep's jitter in [0, 1).
    """
    B = bodies.shape[0]
    C = bodies.shape[1] - 1
    bounced = np.zeros(2, dtype=np.bool_)
    for b in range(B):
        for c in range(C):
            any_bounce = False
            for axis in range(2):
                moved = bodies[b, 1 + c, axis] + bodies[b, 1 + c, 2 + axis] * dt
                d_lo = wall_lo[b, axis] - moved
                d_hi = wall_hi[b, axis] - moved
                # Reflect past W - r (strict, as the capsule overlap) or at <= r (equality too).
                hit_hi = d_hi * d_hi < wall_reach2
                hit_lo = d_lo * d_lo < wall_reach2 or moved == lo[b, axis]
                if hit_hi:
                    bodies[b, 1 + c, axis] = hi[b, axis]
                elif hit_lo:
                    bodies[b, 1 + c, axis] = lo[b, axis]
                else:
                    bodies[b, 1 + c, axis] = moved
                bounced[axis] = hit_hi or hit_lo
                any_bounce = any_bounce or bounced[axis]
            if any_bounce:
                j = jitter[b, c]
                dx = direction[b, c, 0]
                dy = direction[b, c, 1]
                if bounced[0]:
                    dx = -dx * (1.0 + 0.5 * j)
                if bounced[1]:
                    dy = -dy * (1.0 + 0.5 * j)
                norm = np.sqrt(dx * dx + dy * dy)
                dx = dx / norm
                dy = dy / norm
                direction[b, c, 0] = dx
                direction[b, c, 1] = dy
                s = speed[b, c]
                bodies[b, 1 + c, 2] = dx * s
                bodies[b, 1 + c, 3] = dy * s


@njit(cache=True)
def actions_in_range(actions, num_actions):  # pragma: no cover - compiled
    """Whether every entry of an int64 action array lies in ``0 .. num_actions - 1``."""
    for i in range(actions.shape[0]):
        if actions[i] < 0 or actions[i] >= num_actions:
            return False
    return True
