"""Fused CPU kernels (numba) for the trainer's lean loop over the WaterWorld engine.

One call per step chooses every run's action straight from the engine's bodies: tile indices of
the place-cell (PC) and object-vector (OVC) streams, desire weights, the desire-weighted OVF
lookup, the random tie-break and epsilon; a second call computes the features of the states the
step arrived in, for learning. Each does the arithmetic of the torch and numba code it replaces,
in the same order and the same precision, so the lean loop's actions, features and weights are
those of the torchrl Collector loop to the bit (the tests run both):

- env values are float32 roundings of float64 local coordinates (``WaterWorldTorchEnv``);
- tile indices: ``u = (p - lo) / span * N`` in float64, ``floor``, clamp to ``[0, N - 1]``
  (:meth:`~neorl_torch.nres.tile_map.MultiResolutionMap.indices`);
- PC desire: each creep's tiles with share 1, or, when any creep of the batch lies exactly on an
  interior grid line, the four corner tiles with share 1/4
  (:meth:`~neorl_torch.nres.tile_map.MultiResolutionMap.element_tiles`); OVC desire: the
  origin's tiles and shares;
- lookup: ``desire_weighted_values`` of :mod:`neorl_torch.agent._ovf_kernels`, summed over the
  modalities in the agent's order, starting from zero;
- action: greedy with ties broken by the larger ``1 + u``, a uniform random action with
  probability epsilon (:meth:`~neorl_torch.agent.NeoRLAgent.forward`), with the counter-based
  uniforms of :mod:`neorl_torch.agent.random`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from neorl_torch.kernel_flags import NO_NAN_INF as _FAST

#: Digest of the package modules these kernels compile in (numba's cache sees only this file):
#: tests/test_kernel_cache.py holds it to their sources, so an edit there recompiles these.
KERNEL_DEPENDENCIES_SHA256 = "395bf1cdd383937c"

_M32 = np.uint64(0xFFFFFFFF)


@njit(inline="always")
def _mix32(x):  # pragma: no cover - compiled
    """lowbias32 on a uint32 value held in a uint64 (as :func:`neorl_torch.agent.random._mix32`)."""
    x = x ^ (x >> np.uint64(16))
    x = (x * np.uint64(0x7FEB352D)) & _M32
    x = x ^ (x >> np.uint64(15))
    x = (x * np.uint64(0x846CA68B)) & _M32
    return x ^ (x >> np.uint64(16))


@njit(inline="always")
def _uniform(key, step_mix, lane):  # pragma: no cover - compiled
    """Uniform ``lane`` of a run with key ``key`` at the step whose mixed counter is step_mix."""
    h = _mix32((np.uint64(key) & _M32) ^ step_mix)
    lanes = (np.uint64(lane) * np.uint64(0x85EBCA6B) + np.uint64(0x27D4EB2F)) & _M32
    return np.float64(_mix32(h ^ lanes)) * (1.0 / 4294967296.0)


@njit(inline="always")
def _tile(x, y, lo, span, n, n_max, stride, offset):  # pragma: no cover - compiled
    """Active feature of one resolution for the point (x, y) (float64)."""
    ux = (x - lo[0]) / span[0] * n
    uy = (y - lo[1]) / span[1] * n
    ix = min(max(np.floor(ux), 0.0), n_max)
    iy = min(max(np.floor(uy), 0.0), n_max)
    return np.int64(ix) + np.int64(iy) * stride + offset


@njit(inline="always")
def _add_values(w, rows, phi, k, v, width, k0, tile_blocks, A, out):
    """out[a] += v * Q_k(x, a) over the blocks reading OVF k (as desire_weighted_values)."""
    for m in range(tile_blocks.shape[1]):  # pragma: no cover - compiled
        j = tile_blocks[k, m]
        if j < 0:
            break
        wj = width[j]
        base = rows[phi[j]] + (k - k0[j])
        for a in range(A):
            out[a] += v * w[base + a * wj]


@njit(inline="always")
def _extra_features(phi, M, vx, vy, nav_offsets, ex_int, ex_float):  # pragma: no cover
    """phi[M + e] for each extra map block e, from the stream's velocity (vx, vy) (float64).

    ``ex_int[e]`` is (kind, V or N, position resolution, first feature of the block) and
    ``ex_float[e]`` (N, lo_x, lo_y, span_x, span_y) of the velocity tiles: kind 0 is a velocity
    map (:class:`~neorl_torch.nres.tile_map.MultiResolutionMap`), kind 1 a
    :class:`~neorl_torch.nres.tile_map.ConjunctiveMap`, whose position tile is the navigation
    map's tile ``phi[i]`` of its resolution i.
    """
    for e in range(ex_int.shape[0]):
        n = ex_float[e, 0]
        ux = (vx - ex_float[e, 1]) / ex_float[e, 3] * n
        uy = (vy - ex_float[e, 2]) / ex_float[e, 4] * n
        ix = min(max(np.floor(ux), 0.0), n - 1.0)
        iy = min(max(np.floor(uy), 0.0), n - 1.0)
        stride = ex_int[e, 1]
        v = np.int64(ix) + np.int64(iy) * stride
        if ex_int[e, 0] == 0:
            phi[M + e] = v + ex_int[e, 3]
        else:
            i = ex_int[e, 2]
            phi[M + e] = (phi[i] - nav_offsets[i]) * (stride * stride) + v + ex_int[e, 3]


@njit(inline="always")
def _novelty_sum(counts, phis, a, A):  # pragma: no cover - compiled
    """Sum over a modality's streams and blocks of ``1 / sqrt(1 + n)`` for action a (float32).

    The order of torch's CPU sum over those dims (``NeoRLAgent._novelty``): sequential, with
    every full run of 16 terms moved to a second accumulator (its cascade sum below 256 terms).
    """
    one = np.float32(1.0)
    acc0 = np.float32(0.0)
    acc1 = np.float32(0.0)
    i = 0
    for s in range(phis.shape[0]):
        for j in range(phis.shape[1]):
            acc0 = acc0 + one / np.sqrt(one + counts[phis[s, j] * A + a])
            i += 1
            if i % 16 == 0:
                acc1 = acc1 + acc0
                acc0 = np.float32(0.0)
    return acc0 + acc1


@njit(inline="always")
def _far(cx, cy, ax, ay, radius2):  # pragma: no cover - compiled
    """Whether creep (cx, cy) is farther than sqrt(radius2) from the agent (float32 maths)."""
    dx = np.float32(cx - ax)
    dy = np.float32(cy - ay)
    return np.float32(dx * dx + dy * dy) > radius2


@njit(inline="always")
def _aversion_scale(bodies, origin, creep_kind, desire_by_kind, r, ax, ay, radius2, balance):
    """The factor of run r's negative creep desires under ``aversion_balance`` (1 when off)."""
    one = np.float32(1.0)  # pragma: no cover - compiled
    if not balance:
        return one
    positive = np.float32(0.0)
    aversive = np.float32(0.0)
    for c in range(bodies.shape[1] - 1):
        value = desire_by_kind[r, creep_kind[r, c]]
        if value < 0.0:
            cx = np.float32(bodies[r, 1 + c, 0] - origin[r, 0])
            cy = np.float32(bodies[r, 1 + c, 1] - origin[r, 1])
            if _far(cx, cy, ax, ay, radius2):
                value = np.float32(0.0)
        positive = positive + max(value, np.float32(0.0))
        aversive = aversive - min(value, np.float32(0.0))
    if positive > 0.0 and aversive > positive:
        return np.float32(positive / aversive)
    return one


@njit(cache=True)
def pc_on_grid_line(bodies, origin, lo, span, n):  # pragma: no cover - compiled
    """Whether any creep of the batch lies exactly on an interior grid line of the PC map.

    Then the PC desire of every run uses the four corner tiles (``element_tiles``).
    """
    B = bodies.shape[0]
    C = bodies.shape[1] - 1
    for b in range(B):
        for c in range(C):
            for axis in range(2):
                p = np.float64(np.float32(bodies[b, 1 + c, axis] - origin[b, axis]))
                unit = (p - lo[axis]) / span[axis]
                for i in range(n.shape[0]):
                    u = unit * n[i]
                    if u == np.floor(u) and u > 0.0 and u < n[i]:
                        return True
    return False


@njit(parallel=True, cache=True, fastmath=_FAST)
def act(
    bodies, origin, creep_kind, desire_by_kind, keys, counter, epsilon, num_actions,
    order, corner,
    pc_w, pc_lo, pc_span, pc_n, pc_stride, pc_offsets, pc_rows, pc_width, pc_k0, pc_blocks,
    ovc_w, ovc_lo, ovc_span, ovc_n, ovc_stride, ovc_offsets, ovc_rows, ovc_width, ovc_k0,
    ovc_blocks, ovc_tiles, ovc_shares,
    t, actions, pc_phi, ovc_phi, pc_res_weight, ovc_res_weight, ovc_tile_res, aversion_radius2,
    aversion_balance, pc_ex_int, pc_ex_float, ovc_ex_int, ovc_ex_float, bonus, pc_counts,
    ovc_counts,
):  # pragma: no cover - compiled
    """Every run's action for the worlds' current state, and the features of that state.

    Args:
        bodies (float64 [R, 1 + C, 4]): the engine's body records (global px).
        origin (float64 [R, 2]): each world's top-left corner.
        creep_kind (int64 [R, C]): kinds.
        desire_by_kind (float32 [R, 2]): desire of a green and of a red creep, per run.
        keys (int64 [R]): the runs' random keys.
        counter (int): the agents' step counter (which uniforms to draw).
        epsilon (float): exploration rate.
        num_actions (int): A.
        order (int64 [2]): modality codes in the agent's order (0 PC, 1 OVC, -1 none).
        corner (bool): PC desire on corner tiles (see :func:`pc_on_grid_line`).
        pc_w (float32 [R, P]): the PC layer's weights.
        pc_lo (float64 [2]): the PC map's box corner.
        pc_span (float64 [2]): the PC map's box side.
        pc_n (float64 [M]): resolutions.
        pc_stride (int64 [M]): resolutions as integers.
        pc_offsets (int64 [M]): first feature of each resolution.
        pc_rows (int64 [R, F]): where each feature's row starts in the PC layer's weights.
        pc_width (int64 [n]): OVFs reading each block.
        pc_k0 (int64 [n]): first OVF reading each block.
        pc_blocks (int64 [K, L]): blocks reading each OVF.
        ovc_w (float32 [R, P]): the OVC layer's weights.
        ovc_lo (float64 [2]): as pc_lo, for OVC.
        ovc_span (float64 [2]): as pc_span, for OVC.
        ovc_n (float64 [M]): as pc_n, for OVC.
        ovc_stride (int64 [M]): as pc_stride, for OVC.
        ovc_offsets (int64 [M]): as pc_offsets, for OVC.
        ovc_rows (int64 [R, F]): as pc_rows, for OVC.
        ovc_width (int64 [n]): as pc_width, for OVC.
        ovc_k0 (int64 [n]): as pc_k0, for OVC.
        ovc_blocks (int64 [K, L]): as pc_blocks, for OVC.
        ovc_tiles (int64 [U]): the origin's tiles.
        ovc_shares (float32 [U]): the origin's shares.
        t (int): step of the batch the features go to.
        actions (int64 [R, T], out): column t gets the actions.
        pc_phi (int64 [R, T, 1, M], out): column t gets the PC features (may be empty without
            PC).
        ovc_phi (int64 [R, T, C, M], out): column t gets the OVC features (may be empty).
        pc_res_weight (float32 [M]): weight of each PC resolution's OVFs (the agent's
            ``resolution_weights``; ones for the paper's sum).
        ovc_res_weight (float32 [M]): as pc_res_weight, for OVC.
        ovc_tile_res (int64 [U]): the resolution of each of the origin's tiles.
        aversion_radius2 (float32): the agent's ``aversion_radius`` squared: a creep with
            negative desire farther than that from the agent counts nothing (inf: always counts).
        aversion_balance (bool): scale negative desires so that together they weigh no more
            than the positive ones (the agent's ``aversion_balance``).
        pc_ex_int (int64 [E, 4]): the PC modality's extra map blocks (see
            :func:`_extra_features`; E = 0 without extra maps).
        pc_ex_float (float64 [E, 5]): as pc_ex_int.
        ovc_ex_int (int64 [E, 4]): as pc_ex_int, for OVC.
        ovc_ex_float (float64 [E, 5]): as pc_ex_float, for OVC.
        bonus (float): the agent's ``exploration_bonus`` b (0: none).
        pc_counts (float32 [R, F * A]): the PC layer's update counts (read when b > 0).
        ovc_counts (float32 [R, F * A]): as pc_counts, for OVC.
    """
    R = bodies.shape[0]
    C = bodies.shape[1] - 1
    A = num_actions
    M_pc = pc_n.shape[0]
    M_ovc = ovc_n.shape[0]
    step_mix = _mix32((np.uint64(counter) * np.uint64(0x9E3779B9) + np.uint64(0x632BE5AB)) & _M32)
    b32 = np.float32(bonus)
    for r in prange(R):
        total = np.zeros(A, dtype=np.float32)
        q = np.empty(A, dtype=np.float32)
        ax = np.float32(bodies[r, 0, 0] - origin[r, 0])
        ay = np.float32(bodies[r, 0, 1] - origin[r, 1])
        vx = np.float64(np.float32(bodies[r, 0, 2]))
        vy = np.float64(np.float32(bodies[r, 0, 3]))
        scale = _aversion_scale(bodies, origin, creep_kind, desire_by_kind, r, ax, ay,
                                aversion_radius2, aversion_balance)
        for slot in range(2):
            code = order[slot]
            if code < 0:
                continue
            for a in range(A):
                q[a] = 0.0
            if code == 0:
                phi = pc_phi[r, t, 0]
                for i in range(M_pc):
                    phi[i] = _tile(np.float64(ax), np.float64(ay), pc_lo, pc_span, pc_n[i],
                                   pc_n[i] - 1.0, pc_stride[i], pc_offsets[i])
                _extra_features(phi, M_pc, vx, vy, pc_offsets, pc_ex_int, pc_ex_float)
                for c in range(C):
                    value = desire_by_kind[r, creep_kind[r, c]]
                    cx32 = np.float32(bodies[r, 1 + c, 0] - origin[r, 0])
                    cy32 = np.float32(bodies[r, 1 + c, 1] - origin[r, 1])
                    if value < 0.0:
                        if _far(cx32, cy32, ax, ay, aversion_radius2):
                            value = np.float32(0.0)
                        else:
                            value = value * scale
                    cx = np.float64(cx32)
                    cy = np.float64(cy32)
                    for i in range(M_pc):
                        n = pc_n[i]
                        ux = (cx - pc_lo[0]) / pc_span[0] * n
                        uy = (cy - pc_lo[1]) / pc_span[1] * n
                        fx = np.floor(ux)
                        fy = np.floor(uy)
                        upper_x = np.int64(min(max(fx, 0.0), n - 1.0))
                        upper_y = np.int64(min(max(fy, 0.0), n - 1.0))
                        stride = pc_stride[i]
                        base = pc_offsets[i]
                        if not corner:
                            v = np.float32(1.0) * value * pc_res_weight[i]
                            if v != 0.0:
                                k = base + upper_y * stride + upper_x
                                _add_values(pc_w[r], pc_rows[r], phi, k, v, pc_width, pc_k0,
                                            pc_blocks, A, q)
                            continue
                        lower_x = upper_x - 1 if (ux == fx and ux > 0.0 and ux < n) else upper_x
                        lower_y = upper_y - 1 if (uy == fy and uy > 0.0 and uy < n) else upper_y
                        v = np.float32(0.25) * value * pc_res_weight[i]
                        if v == 0.0:
                            continue
                        for corner_index in range(4):
                            ix = lower_x if corner_index % 2 == 0 else upper_x
                            iy = lower_y if corner_index < 2 else upper_y
                            k = base + iy * stride + ix
                            _add_values(pc_w[r], pc_rows[r], phi, k, v, pc_width, pc_k0,
                                        pc_blocks, A, q)
            else:
                for c in range(C):
                    phi = ovc_phi[r, t, c]
                    cx = np.float32(bodies[r, 1 + c, 0] - origin[r, 0])
                    cy = np.float32(bodies[r, 1 + c, 1] - origin[r, 1])
                    px = np.float64(np.float32(ax - cx))
                    py = np.float64(np.float32(ay - cy))
                    for i in range(M_ovc):
                        phi[i] = _tile(px, py, ovc_lo, ovc_span, ovc_n[i], ovc_n[i] - 1.0,
                                       ovc_stride[i], ovc_offsets[i])
                    _extra_features(phi, M_ovc, vx, vy, ovc_offsets, ovc_ex_int, ovc_ex_float)
                    value = desire_by_kind[r, creep_kind[r, c]]
                    if value < 0.0:
                        if _far(cx, cy, ax, ay, aversion_radius2):
                            value = np.float32(0.0)
                        else:
                            value = value * scale
                    for d in range(ovc_tiles.shape[0]):
                        v = value * ovc_shares[d] * ovc_res_weight[ovc_tile_res[d]]
                        if v == 0.0:
                            continue
                        _add_values(ovc_w[r], ovc_rows[r], phi, ovc_tiles[d], v, ovc_width,
                                    ovc_k0, ovc_blocks, A, q)
            for a in range(A):
                total[a] += q[a]
        if b32 != 0.0:
            # The greedy choice adds b times the mean novelty of the modalities (_novelty).
            novelty = np.zeros(A, dtype=np.float32)
            modalities = 0
            for slot in range(2):
                code = order[slot]
                if code < 0:
                    continue
                modalities += 1
                phis = pc_phi[r, t] if code == 0 else ovc_phi[r, t]
                counts = pc_counts[r] if code == 0 else ovc_counts[r]
                size = np.float32(phis.shape[0] * phis.shape[1])
                for a in range(A):
                    novelty[a] += _novelty_sum(counts, phis, a, A) / size
            for a in range(A):
                total[a] = total[a] + b32 * (novelty[a] / np.float32(modalities))
        # Greedy on the total, ties broken by 1 + u; epsilon-random otherwise.
        best = total[0]
        for a in range(1, A):
            best = max(best, total[a])
        greedy = 0
        score = -1.0
        for a in range(A):
            s = (1.0 + _uniform(keys[r], step_mix, a)) if total[a] == best else 0.0
            if s > score:
                score = s
                greedy = a
        if _uniform(keys[r], step_mix, A) < epsilon:
            actions[r, t] = min(np.int64(_uniform(keys[r], step_mix, A + 1) * A), A - 1)
        else:
            actions[r, t] = greedy


@njit(cache=True)
def arrived(
    bodies, origin, caught, contact_position, contact_kind, reward, board_reset,
    pc_lo, pc_span, pc_n, pc_stride, pc_offsets,
    ovc_lo, ovc_span, ovc_n, ovc_stride, ovc_offsets,
    t, pc_next, ovc_next, pc_valid, ovc_valid, rewards, green, red,
    pc_ex_int, pc_ex_float, ovc_ex_int, ovc_ex_float,
):  # pragma: no cover - compiled
    """Features of the states a step arrived in, and the step's outcome, into column t.

    x' of PC is the agent's new position; x' of an OVC stream is the agent minus its creep, at
    the catch test if the creep was caught (``ObjectVectorCells.next_navigation_points``). A board
    reset makes every stream's transition invalid.

    Args:
        bodies (float64 [R, 1 + C, 4]): body records after the step.
        origin (float64 [R, 2]): each world's top-left corner.
        caught (bool [R, C]): the step's catches.
        contact_position (float64 [R, C, 2]): creep centres at the catch test (local px).
        contact_kind (int64 [R, C]): creep kinds at the catch test.
        reward (float64 [R]): the step's reward.
        board_reset (bool [R]): the board was reset.
        pc_lo (float64 [2]): as in :func:`act`.
        pc_span (float64 [2]): as in :func:`act`.
        pc_n (float64 [M]): as in :func:`act`; empty skips PC.
        pc_stride (int64 [M]): as in :func:`act`.
        pc_offsets (int64 [M]): as in :func:`act`.
        ovc_lo (float64 [2]): as in :func:`act`.
        ovc_span (float64 [2]): as in :func:`act`.
        ovc_n (float64 [M]): as in :func:`act`; empty skips OVC.
        ovc_stride (int64 [M]): as in :func:`act`.
        ovc_offsets (int64 [M]): as in :func:`act`.
        t (int): column.
        pc_next (int64 [R, T, 1, M], out): PC features at x'.
        ovc_next (int64 [R, T, C, M], out): OVC features at x'.
        pc_valid (bool [R, T, 1], out): PC transitions to learn.
        ovc_valid (bool [R, T, C], out): OVC transitions to learn.
        rewards (float64 [R, T], out): the reward as the env reports it (float32).
        green (int64 [R, T], out): green catches.
        red (int64 [R, T], out): red catches.
        pc_ex_int (int64 [E, 4]): as in :func:`act`.
        pc_ex_float (float64 [E, 5]): as in :func:`act`.
        ovc_ex_int (int64 [E, 4]): as in :func:`act`.
        ovc_ex_float (float64 [E, 5]): as in :func:`act`.
    """
    R = bodies.shape[0]
    C = bodies.shape[1] - 1
    M_pc = pc_n.shape[0]
    M_ovc = ovc_n.shape[0]
    for r in range(R):
        ax = np.float32(bodies[r, 0, 0] - origin[r, 0])
        ay = np.float32(bodies[r, 0, 1] - origin[r, 1])
        vx = np.float64(np.float32(bodies[r, 0, 2]))
        vy = np.float64(np.float32(bodies[r, 0, 3]))
        valid = not board_reset[r]
        for i in range(M_pc):
            pc_next[r, t, 0, i] = _tile(np.float64(ax), np.float64(ay), pc_lo, pc_span, pc_n[i],
                                        pc_n[i] - 1.0, pc_stride[i], pc_offsets[i])
        if M_pc:
            _extra_features(pc_next[r, t, 0], M_pc, vx, vy, pc_offsets, pc_ex_int, pc_ex_float)
            pc_valid[r, t, 0] = valid
        n_green = 0
        n_red = 0
        for c in range(C):
            if caught[r, c]:
                cx = np.float32(contact_position[r, c, 0])
                cy = np.float32(contact_position[r, c, 1])
                if contact_kind[r, c] == 0:
                    n_green += 1
                else:
                    n_red += 1
            else:
                cx = np.float32(bodies[r, 1 + c, 0] - origin[r, 0])
                cy = np.float32(bodies[r, 1 + c, 1] - origin[r, 1])
            if ovc_n.shape[0]:
                px = np.float64(np.float32(ax - cx))
                py = np.float64(np.float32(ay - cy))
                for i in range(M_ovc):
                    ovc_next[r, t, c, i] = _tile(px, py, ovc_lo, ovc_span, ovc_n[i],
                                                 ovc_n[i] - 1.0, ovc_stride[i], ovc_offsets[i])
                _extra_features(ovc_next[r, t, c], M_ovc, vx, vy, ovc_offsets, ovc_ex_int,
                                ovc_ex_float)
                ovc_valid[r, t, c] = valid
        rewards[r, t] = np.float64(np.float32(reward[r]))
        green[r, t] = n_green
        red[r, t] = n_red
