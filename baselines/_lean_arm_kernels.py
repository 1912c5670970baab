"""Compiled kernels (numba) of the lean loops of the cheap arms: random, chase and linear Q.

Each does the arithmetic of the torch code it stands in for, in the same order and the same
precision, so the lean loops' actions, weights and rewards are those of the torchrl loops to
the bit (``tests/baselines/test_lean_arms.py`` runs both):

- env values are float32 roundings of the engine's float64 local coordinates
  (``WaterWorldTorchEnv``); a Python float meeting a float32 tensor is first rounded to float32;
- ``Tensor.norm(dim=-1)`` of a float32 pair ``(a, b)`` is ``sqrt(fma(b, b, a * a))`` in float32
  (torch's CPU kernel); :func:`_norm2` does the same with LLVM's fused multiply-add;
- ``Tensor.sum(dim)`` over a non-innermost float32 dimension adds in torch's cascade
  (``multi_row_sum`` of ATen's SumKernel: partial sums of 16 (or more) terms, levels combined
  last); :func:`_cascade_sum_q` replays it;
- counter-based uniforms as :func:`neorl_torch.agent.random.uniform`.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from neorl_torch.train._lean_kernels import _M32, _mix32, _tile, _uniform

#: Digest of the package modules these kernels compile in (numba's cache sees only this file):
#: tests/test_kernel_cache.py holds it to their sources, so an edit there recompiles these.
KERNEL_DEPENDENCIES_SHA256 = "7fe4edf5ebd2b18a"


@intrinsic
def _fma32(typingctx, a, b, c):  # pragma: no cover - compiled
    """float32 fused multiply-add ``a * b + c`` with one rounding (``llvm.fma.f32``)."""
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context, builder, signature, args):
        f = context.get_value_type(types.float32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(f, [f, f, f]), "llvm.fma.f32"
        )
        return builder.call(fn, args)

    return sig, codegen


@njit(inline="always")
def _norm2(a, b):  # pragma: no cover - compiled
    """``torch.tensor([a, b]).norm()`` of float32 a, b, to the bit."""
    return np.sqrt(_fma32(b, b, a * a))


@njit(inline="always")
def _step_mix(counter):  # pragma: no cover - compiled
    """The mixed step counter of :func:`neorl_torch.agent.random.uniform`."""
    return _mix32((np.uint64(counter) * np.uint64(0x9E3779B9) + np.uint64(0x632BE5AB)) & _M32)


@njit(inline="always")
def _level_power(n):  # pragma: no cover - compiled
    """log2 of the partial-sum length of torch's cascade sum over n terms."""
    ceil_log2 = 0
    while (1 << ceil_log2) < n:
        ceil_log2 += 1
    return max(4, ceil_log2 // 4)


# ---------------------------------------------------------------------------- engine outcome
@njit(cache=True)
def outcome(reward, caught, contact_kind, green_kind, t, rewards, rewards32,
            green, red):  # pragma: no cover - compiled
    """Note step t's reward and catches in [R, T] arrays (``batch_outcome`` of the recorder).

    The reward as the env rounds it (float32, into ``rewards32``) and as the recorder reads it
    (that float32 as float64, into ``rewards``); green and red count the caught creeps by kind.
    """
    R, C = caught.shape
    for r in range(R):
        g = 0
        d = 0
        for c in range(C):
            if caught[r, c]:
                if contact_kind[r, c] == green_kind:
                    g += 1
                else:
                    d += 1
        x = np.float32(reward[r])
        rewards32[r, t] = x
        rewards[r, t] = np.float64(x)
        green[r, t] = g
        red[r, t] = d


@njit(cache=True)
def maze_outcome(reward, reached, steps_of_trial, board_reset, t, rewards, rewards32, green,
                 trial_steps, ended):  # pragma: no cover - compiled
    """Note step t of B water mazes in [R, T] arrays, as the recorder reads the env's batch.

    The reward (float32, then float64), the platform reaches as green, the trial clock and the
    restarts (``board_reset``).
    """
    for r in range(reward.shape[0]):
        x = np.float32(reward[r])
        rewards32[r, t] = x
        rewards[r, t] = np.float64(x)
        green[r, t] = 1 if reached[r] else 0
        trial_steps[r, t] = steps_of_trial[r]
        ended[r, t] = board_reset[r]


# ---------------------------------------------------------------------------- random
@njit(cache=True)
def random_actions(keys, counter, num_actions, out):  # pragma: no cover - compiled
    """``RandomPolicy``: action = floor(u * A) (clamped to A - 1) of the run's uniform lane 0."""
    mix = _step_mix(counter)
    for r in range(keys.shape[0]):
        a = np.int64(_uniform(keys[r], mix, 0) * num_actions)
        out[r] = min(a, num_actions - 1)


# ---------------------------------------------------------------------------- chase
@njit(cache=True)
def chase_actions(
    bodies, origin, creep_kind, green_kind, red_kind, directions, accel, speed, gain, lead,
    avoid_on, avoid_speed, avoid_radius, out,
):  # pragma: no cover - compiled
    """``ChasePolicy`` on WaterWorld from the engine's bodies, float32 as the torch code.

    Args:
        bodies (float64 [R, 1 + C, 4]): the engine's records (x, y, vx, vy; global px).
        origin (float64 [R, 2]): each world's corner.
        creep_kind (int64 [R, C]): kinds.
        green_kind (int): the green code.
        red_kind (int): the red code.
        directions (float32 [A, 2]): the actions' unit vectors.
        accel (float32): the agent's acceleration per step (px/s).
        speed (float32): the chase's desired speed.
        gain (float32): its speed per px of distance.
        lead (float32): its lead of the target.
        avoid_on (bool): ``avoid > 0``.
        avoid_speed (float32): ``avoid * speed`` (rounded once, as the Python product is).
        avoid_radius (float32): the red creeps' reach.
        out (int64 [R], out): actions.
    """
    R = bodies.shape[0]
    C = creep_kind.shape[1]
    A = directions.shape[0]
    tiny = np.float32(1e-6)
    zero = np.float32(0.0)
    ox = np.empty(C, dtype=np.float32)
    oy = np.empty(C, dtype=np.float32)
    dist = np.empty(C, dtype=np.float32)
    push_x = np.empty(C, dtype=np.float32)
    push_y = np.empty(C, dtype=np.float32)
    level = _level_power(C)
    for r in range(R):
        px = np.float32(bodies[r, 0, 0] - origin[r, 0])
        py = np.float32(bodies[r, 0, 1] - origin[r, 1])
        vx = np.float32(bodies[r, 0, 2])
        vy = np.float32(bodies[r, 0, 3])
        best = -1
        best_d = np.float32(np.inf)
        for c in range(C):
            ox[c] = np.float32(bodies[r, 1 + c, 0] - origin[r, 0]) - px
            oy[c] = np.float32(bodies[r, 1 + c, 1] - origin[r, 1]) - py
            dist[c] = _norm2(ox[c], oy[c])
            d = dist[c] if creep_kind[r, c] == green_kind else np.float32(np.inf)
            if best < 0 or d < best_d:
                best, best_d = c, d
        tvx = np.float32(bodies[r, 1 + best, 2])
        tvy = np.float32(bodies[r, 1 + best, 3])
        tdist = _norm2(ox[best], oy[best])
        aim_x = ox[best] + lead * tvx * tdist / speed
        aim_y = oy[best] + lead * tvy * tdist / speed
        aim_d = max(_norm2(aim_x, aim_y), tiny)
        pull = min(gain * aim_d, speed)
        dx = aim_x / aim_d * pull
        dy = aim_y / aim_d * pull
        if avoid_on:
            for c in range(C):
                close = max((avoid_radius - dist[c]) / avoid_radius, zero)
                if creep_kind[r, c] != red_kind:
                    close = zero
                dc = max(dist[c], tiny)
                push_x[c] = close * (-ox[c] / dc)
                push_y[c] = close * (-oy[c] / dc)
            dx = dx + avoid_speed * _cascade_sum(push_x, level)
            dy = dy + avoid_speed * _cascade_sum(push_y, level)
        pick = 0
        pick_d = np.float32(np.inf)
        for a in range(A):
            ex = (vx + accel * directions[a, 0]) - dx
            ey = (vy + accel * directions[a, 1]) - dy
            e = _norm2(ex, ey)
            if a == 0 or e < pick_d:
                pick, pick_d = a, e
        out[r] = pick


@njit(cache=True)
def chase_platform_actions(bodies, origin, platform, directions, accel, speed, gain,
                           out):  # pragma: no cover - compiled
    """``ChasePolicy`` on the water maze: steer at the platform, float32 as the torch code.

    Args:
        bodies (float64 [R, 1 + C, 4]): the maze engine's records (x, y, vx, vy; global px).
        origin (float64 [R, 2]): each world's corner.
        platform (float32 [2]): the platform's centre (px).
        directions (float32 [A, 2]): the actions' unit vectors.
        accel (float32): the agent's acceleration per step (px/s).
        speed (float32): the chase's desired speed.
        gain (float32): its speed per px of distance.
        out (int64 [R], out): actions.
    """
    R = bodies.shape[0]
    A = directions.shape[0]
    tiny = np.float32(1e-6)
    for r in range(R):
        vx = np.float32(bodies[r, 0, 2])
        vy = np.float32(bodies[r, 0, 3])
        aim_x = platform[0] - np.float32(bodies[r, 0, 0] - origin[r, 0])
        aim_y = platform[1] - np.float32(bodies[r, 0, 1] - origin[r, 1])
        aim_d = max(_norm2(aim_x, aim_y), tiny)
        pull = min(gain * aim_d, speed)
        dx = aim_x / aim_d * pull
        dy = aim_y / aim_d * pull
        pick = 0
        pick_d = np.float32(np.inf)
        for a in range(A):
            e = _norm2((vx + accel * directions[a, 0]) - dx, (vy + accel * directions[a, 1]) - dy)
            if a == 0 or e < pick_d:
                pick, pick_d = a, e
        out[r] = pick


# ---------------------------------------------------------------------------- NRES inputs
@njit(inline="always")
def _nres_active(ax, ay, cx, cy, sign, pc_lo, pc_span, ovc_lo, ovc_span, n, stride, offsets,
                 blocks, index, value):  # pragma: no cover - compiled
    """One state's active NRES features and values: the one compiled definition of the input.

    The twin of :class:`~neorl_torch.baselines.nres_features.NRESFeatures` (linear Q's and
    DQN's ``nres`` input), which :func:`nres_features` (engine states) and :func:`nres_sparse`
    (flat observations) both call: per stream, PC first, then one OVC stream per creep slot,
    one feature per resolution, at ``blocks[stream] + feature``; PC values are +1, an OVC
    stream's its creep's sign.

    Args:
        ax (float32): the agent's x (local px).
        ay (float32): its y.
        cx (float32 [C]): the creeps' x (local px).
        cy (float32 [C]): their y.
        sign (float32 [C]): each creep's sign (+1 green, -1 red).
        pc_lo (float64 [2]): the PC map's box corner.
        pc_span (float64 [2]): its side.
        ovc_lo (float64 [2]): the OVC map's box corner.
        ovc_span (float64 [2]): its side.
        n (float64 [M]): resolutions (both maps).
        stride (int64 [M]): resolutions as integers.
        offsets (int64 [M]): first feature of each resolution.
        blocks (int64 [1 + C]): first feature of each stream's block.
        index (int64 [(1 + C) M], out): active features.
        value (float32 [(1 + C) M], out): their values.
    """
    M = n.shape[0]
    for k in range(M):
        index[k] = blocks[0] + _tile(np.float64(ax), np.float64(ay), pc_lo, pc_span, n[k],
                                     n[k] - 1.0, stride[k], offsets[k])
        value[k] = 1.0
    for c in range(cx.shape[0]):
        px = np.float64(np.float32(ax - cx[c]))
        py = np.float64(np.float32(ay - cy[c]))
        for k in range(M):
            j = (1 + c) * M + k
            index[j] = blocks[1 + c] + _tile(px, py, ovc_lo, ovc_span, n[k], n[k] - 1.0,
                                             stride[k], offsets[k])
            value[j] = sign[c]


@njit(cache=True)
def nres_features(
    bodies, origin, creep_kind, green_kind, pc_lo, pc_span, ovc_lo, ovc_span, n, stride,
    offsets, blocks, t, index, value,
):  # pragma: no cover - compiled
    """``NRESFeatures`` of the engine's states (linear Q): active features and values, column t.

    Args:
        bodies (float64 [R, 1 + C, 4]): the engine's records (x, y, vx, vy; global px).
        origin (float64 [R, 2]): each world's corner.
        creep_kind (int64 [R, C]): kinds.
        green_kind (int): the green code.
        pc_lo (float64 [2]): the PC map's box corner.
        pc_span (float64 [2]): its side.
        ovc_lo (float64 [2]): the OVC map's box corner.
        ovc_span (float64 [2]): its side.
        n (float64 [M]): resolutions (both maps).
        stride (int64 [M]): resolutions as integers.
        offsets (int64 [M]): first feature of each resolution.
        blocks (int64 [1 + C]): first feature of each stream's block
            (:meth:`~neorl_torch.baselines.nres_features.NRESFeatures.kernel_tables`).
        t (int): the column to write.
        index (int64 [R, T', (1 + C) M], out): active features.
        value (float32 [R, T', (1 + C) M], out): their values (+1 PC, +-1 OVC by kind).
    """
    R = bodies.shape[0]
    C = creep_kind.shape[1]
    cx = np.empty(C, dtype=np.float32)
    cy = np.empty(C, dtype=np.float32)
    sign = np.empty(C, dtype=np.float32)
    for r in range(R):
        ax = np.float32(bodies[r, 0, 0] - origin[r, 0])
        ay = np.float32(bodies[r, 0, 1] - origin[r, 1])
        for c in range(C):
            cx[c] = np.float32(bodies[r, 1 + c, 0] - origin[r, 0])
            cy[c] = np.float32(bodies[r, 1 + c, 1] - origin[r, 1])
            sign[c] = np.float32(1.0) if creep_kind[r, c] == green_kind else np.float32(-1.0)
        _nres_active(ax, ay, cx, cy, sign, pc_lo, pc_span, ovc_lo, ovc_span, n, stride, offsets,
                     blocks, index[r, t], value[r, t])


@njit(cache=True)
def nres_sparse(
    obs, pc_lo, pc_span, ovc_lo, ovc_span, n, stride, offsets, blocks, index, value,
):  # pragma: no cover - compiled
    """``NRESFeatures.from_observation`` of flat observations (DQN's lean loop).

    Args:
        obs (float32 [N, 4 + 5C]): flat observations (agent x, y, vx, vy, then per creep x, y,
            vx, vy and its kind sign, +1 green, -1 red).
        pc_lo (float64 [2]): the PC map's box corner.
        pc_span (float64 [2]): its side.
        ovc_lo (float64 [2]): the OVC map's box corner.
        ovc_span (float64 [2]): its side.
        n (float64 [M]): resolutions (both maps).
        stride (int64 [M]): resolutions as integers.
        offsets (int64 [M]): first feature of each resolution.
        blocks (int64 [1 + C]): first feature of each stream's block
            (:meth:`~neorl_torch.baselines.nres_features.NRESFeatures.kernel_tables`).
        index (int64 [N, (1 + C) M], out): active inputs.
        value (float32 [N, (1 + C) M], out): their values.
    """
    for i in range(obs.shape[0]):
        _nres_active(obs[i, 0], obs[i, 1], obs[i, 4::5], obs[i, 5::5], obs[i, 8::5], pc_lo,
                     pc_span, ovc_lo, ovc_span, n, stride, offsets, blocks, index[i], value[i])


# ---------------------------------------------------------------------------- linear Q
@njit(inline="always")
def _cascade_sum(terms, level_power):  # pragma: no cover - compiled
    """``terms.sum()`` of float32 terms [n] in torch's order over a non-innermost dimension."""
    n = terms.shape[0]
    step = 1 << level_power
    mask = step - 1
    acc0 = np.float32(0.0)
    acc1 = np.float32(0.0)
    acc2 = np.float32(0.0)
    acc3 = np.float32(0.0)
    i = 0
    while i + step <= n:
        for _ in range(step):
            acc0 += terms[i]
            i += 1
        acc1 += acc0
        acc0 = np.float32(0.0)
        if (i & (mask << level_power)) == 0:
            acc2 += acc1
            acc1 = np.float32(0.0)
            if (i & (mask << (2 * level_power))) == 0:
                acc3 += acc2
                acc2 = np.float32(0.0)
    while i < n:
        acc0 += terms[i]
        i += 1
    acc0 += acc1
    acc0 += acc2
    acc0 += acc3
    return acc0


@njit(inline="always")
def _cascade_sum_q(W, r, a, index, value, level_power, terms):  # pragma: no cover - compiled
    """``(W[r].T[index] * value[:, None]).sum(0)[a]`` in torch's float32 summation order.

    The products go to ``terms`` (float32 [n], scratch), then :func:`_cascade_sum` adds them.
    """
    for i in range(index.shape[0]):
        terms[i] = W[r, a, index[i]] * value[i]
    return _cascade_sum(terms, level_power)


@njit(cache=True)
def linear_q_act(W, index, value, keys, counter, epsilon, t, actions,
                 q_out):  # pragma: no cover - compiled
    """``LinearQ.forward`` on the features of column t: epsilon-greedy, ties at random.

    Args:
        W (float32 [R, A, F]): weights.
        index (int64 [R, T + 1, n]): active features.
        value (float32 [R, T + 1, n]): their values.
        keys (int64 [R]): run keys.
        counter (int): the agent's call counter.
        epsilon (float32): exploration rate (rounded to float32, as torch compares).
        t (int): the step in the batch.
        actions (int64 [R, T], out): column t gets the actions.
        q_out (float32 [R, T, A], out): column t gets the action values.
    """
    R, A, _ = W.shape
    level = _level_power(index.shape[2])
    terms = np.empty(index.shape[2], dtype=np.float32)
    mix = _step_mix(counter)
    for r in range(R):
        best_q = np.float32(-np.inf)
        for a in range(A):
            q = _cascade_sum_q(W, r, a, index[r, t], value[r, t], level, terms)
            q_out[r, t, a] = q
            if a == 0 or q > best_q:
                best_q = q
        greedy = 0
        top = np.float32(-2.0)
        for a in range(A):
            u = np.float32(_uniform(keys[r], mix, a)) if q_out[r, t, a] >= best_q \
                else np.float32(-1.0)
            if u > top:
                greedy, top = a, u
        if np.float32(_uniform(keys[r], mix, A)) < epsilon:
            u = np.float32(_uniform(keys[r], mix, A + 1))
            actions[r, t] = min(np.int64(u * np.float32(A)), A - 1)
        else:
            actions[r, t] = greedy


@njit(cache=True)
def linear_q_learn(W, index, value, actions, reward, gamma, step,
                   deltas):  # pragma: no cover - compiled
    """``LinearQ.learn``: one semi-gradient Q-learning update per step, in time order.

    Args:
        W (float32 [R, A, F], in and out): weights.
        index (int64 [R, T + 1, n]): active features of the batch's states (columns 0..T-1)
            and of the state each step arrived in (column t + 1).
        value (float32 [R, T + 1, n]): their values.
        actions (int64 [R, T]): the actions taken.
        reward (float32 [R, T]): the reward the learner sees.
        gamma (float32): discount.
        step (float32): ``alpha / n``.
        deltas (float32 [R, T], out): the TD errors.
    """
    R, A, _ = W.shape
    T = actions.shape[1]
    level = _level_power(index.shape[2])
    n = index.shape[2]
    terms = np.empty(n, dtype=np.float32)
    for r in range(R):
        for t in range(T):
            a = actions[r, t]
            q_a = _cascade_sum_q(W, r, a, index[r, t], value[r, t], level, terms)
            q_next = np.float32(-np.inf)
            for b in range(A):
                q = _cascade_sum_q(W, r, b, index[r, t + 1], value[r, t + 1], level, terms)
                if b == 0 or q > q_next:
                    q_next = q
            delta = (reward[r, t] + gamma * q_next) - q_a
            deltas[r, t] = delta
            scaled = step * delta
            for j in range(n):
                W[r, a, index[r, t, j]] += scaled * value[r, t, j]
