"""Fused CPU kernels (numba) for the OVF layer's two hot paths: TD learning and behaviour.

As tensor operations, one TD update is a chain of ~25 small gathers, reductions and scatters per
feature block, and runs far below memory bandwidth on a CPU. These loops do the same arithmetic in
one pass per transition, in parallel over runs (each run owns its own weights, so threads never
share a write). ``neorl_torch.agent.ovf`` keeps a pure-torch implementation of the same maths,
which the tests compare against these kernels and which runs wherever numba is missing.

Weights are ``W [R, P]`` float32, one row per run; feature block j lives at ``offset[j]`` of a
row as ``[F_j, A, width_j]`` and covers OVFs ``k0[j] .. k0[j] + width_j``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from neorl_torch.kernel_flags import NO_NAN_INF

#: Digest of the package modules these kernels compile in (numba's cache sees only this file):
#: tests/test_kernel_cache.py holds it to their sources, so an edit there recompiles these.
KERNEL_DEPENDENCIES_SHA256 = "395bf1cdd383937c"

# The shared fast-math flags (kernel_flags.NO_NAN_INF says why the torch reference's bits hold).
_FAST = NO_NAN_INF


@njit(inline="always", fastmath=_FAST)
def _row_max(w, base, width, num_actions, gamma, out):  # pragma: no cover - compiled
    """out[c] = gamma * max over actions b of w[base + b * width + c] (one feature's rows)."""
    r0 = w[base : base + width]
    if num_actions == 4:
        # Four whole rows at once: LLVM vectorises this; a loop over b would not (aliasing).
        r1 = w[base + width : base + 2 * width]
        r2 = w[base + 2 * width : base + 3 * width]
        r3 = w[base + 3 * width : base + 4 * width]
        for c in range(width):
            out[c] = gamma * max(max(r0[c], r1[c]), max(r2[c], r3[c]))
        return
    for c in range(width):
        out[c] = r0[c]
    for b in range(1, num_actions):
        rb = w[base + b * width : base + (b + 1) * width]
        for c in range(width):
            out[c] = max(out[c], rb[c])
    for c in range(width):
        out[c] *= gamma


@njit(parallel=True, cache=True, fastmath=_FAST)
def td_batch(
    W, phi, actions, next_phi, valid, alpha, gamma,
    f0, width, k0, offset, inv_reads, num_actions, num_ovfs, num_nav, overlapping, abs_error,
    counts, count_step,
):  # pragma: no cover - compiled
    """Q-learning over T consecutive steps of S streams for every run, in time order.

    Args:
        W (float32 [R, P]): weights, one row per run, updated in place.
        phi (int64 [R, T, S, n]): active features at x, one per feature block.
        actions (int64 [R, T]): action taken in each run at each step (shared by its streams).
        next_phi (int64 [R, T, S, n]): active features at x'; its first ``num_nav`` entries (the
            navigation map's) are the tiles x' lies in.
        valid (bool [R, T, S]): transitions to learn from (False across a reset).
        alpha (float32): step size.
        gamma (float32): discount.
        f0 (int64 [n]): first feature of each block in the stream's feature space.
        width (int64 [n]): number of OVFs that read each block.
        k0 (int64 [n]): first OVF that reads each block.
        offset (int64 [n]): where each block's weights start in a run's row.
        inv_reads (float32 [K]): ``1 / n_k``, n_k the number of active features OVF k reads.
        num_actions (int): A.
        num_ovfs (int): K.
        num_nav (int): M, the navigation map's resolutions (leading entries of ``next_phi``).
        overlapping (bool): some OVF reads several blocks (all-maps, extra maps); otherwise
            each block's row holds its OVFs' whole value and the max is taken row by row.
        abs_error (float64 [R], out): sum of |delta| over the valid transitions of the last
            step and all OVFs (the error is tracked on one step per call, to stay cheap).
        counts (float32 [R, F * A]): updates so far of each (feature, action) row; read and
            advanced only when ``count_step``.
        count_step (bool): the step size of a row's n-th update is ``max(alpha, 1 / n)``
            (sample averages first, then a constant step); otherwise ``alpha``.
    """
    R, T, S, n = phi.shape
    A, K = num_actions, num_ovfs
    for r in prange(R):
        w = W[r]
        q_next = np.empty((A, K), dtype=np.float32)
        delta = np.empty((S, K), dtype=np.float32)
        err = 0.0
        for t in range(T):
            a = actions[r, t]
            # All streams' errors come from the weights before this step's updates.
            for s in range(S):
                if not valid[r, t, s]:
                    continue
                d = delta[s]
                if overlapping:
                    q_next[:] = 0.0
                    for j in range(n):
                        wj, kj = width[j], k0[j]
                        base = offset[j] + (next_phi[r, t, s, j] - f0[j]) * A * wj
                        for b in range(A):
                            q = q_next[b, kj : kj + wj]
                            row = w[base + b * wj : base + (b + 1) * wj]
                            for c in range(wj):
                                q[c] += row[c]
                    _row_max(q_next.reshape(A * K), 0, K, A, gamma, d)
                else:
                    for j in range(n):
                        wj, kj = width[j], k0[j]
                        base = offset[j] + (next_phi[r, t, s, j] - f0[j]) * A * wj
                        _row_max(w, base, wj, A, gamma, d[kj : kj + wj])
                for i in range(num_nav):
                    d[next_phi[r, t, s, i]] = 1.0  # x' reached tile k: the OVF ends
                for j in range(n):
                    wj, kj = width[j], k0[j]
                    base = offset[j] + ((phi[r, t, s, j] - f0[j]) * A + a) * wj
                    row = w[base : base + wj]
                    dj = d[kj : kj + wj]
                    for c in range(wj):
                        dj[c] -= row[c]
            for s in range(S):
                if not valid[r, t, s]:
                    continue
                d = delta[s]
                if t == T - 1:
                    for k in range(K):
                        err += abs(d[k])
                for j in range(n):
                    wj, kj = width[j], k0[j]
                    base = offset[j] + ((phi[r, t, s, j] - f0[j]) * A + a) * wj
                    row = w[base : base + wj]
                    dj = d[kj : kj + wj]
                    ij = inv_reads[kj : kj + wj]
                    step = alpha
                    if count_step:
                        i = phi[r, t, s, j] * A + a
                        counts[r, i] += 1.0
                        step = max(alpha, np.float32(1.0) / counts[r, i])
                    for c in range(wj):
                        row[c] += step * ij[c] * dj[c]
        abs_error[r] = err


@njit(parallel=True, cache=True, fastmath=_FAST)
def desire_weighted_values(
    W, phi, tiles, desire, f0, width, k0, offset, tile_blocks, num_actions, out,
):  # pragma: no cover - compiled
    """``out[r, a] = sum over s, d of desire[r, s, d] * Q_{tiles[r, s, d]}(x_{r, s}, a)``.

    Entries with zero desire are skipped: only desired OVFs are evaluated.

    Args:
        W (float32 [R, P]): weights, one row per run.
        phi (int64 [R, S, n]): active features of each stream's point, one per feature block.
        tiles (int64 [R, S, D]): the OVFs (tiles) with desire; repeats add up.
        desire (float32 [R, S, D]): the desire of each entry.
        f0 (int64 [n]): first feature of each block in the stream's feature space.
        width (int64 [n]): number of OVFs that read each block.
        k0 (int64 [n]): first OVF that reads each block.
        offset (int64 [n]): where each block's weights start in a run's row.
        tile_blocks (int64 [K, L]): blocks reading OVF k, -1 padded.
        num_actions (int): A.
        out (float32 [R, A], out): the desire-weighted action values.
    """
    R, S, D = tiles.shape
    A = num_actions
    L = tile_blocks.shape[1]
    for r in prange(R):
        w = W[r]
        for a in range(A):
            out[r, a] = 0.0
        for s in range(S):
            for d in range(D):
                v = desire[r, s, d]
                if v == 0.0:
                    continue
                k = tiles[r, s, d]
                for m in range(L):
                    j = tile_blocks[k, m]
                    if j < 0:
                        break
                    wj = width[j]
                    base = offset[j] + (phi[r, s, j] - f0[j]) * A * wj + (k - k0[j])
                    for a in range(A):
                        out[r, a] += v * w[base + a * wj]


@njit(cache=True)
def gather_rows(table, rows):  # pragma: no cover - compiled
    """Sum of the rows ``rows`` of ``table`` (float32 [N, width]).

    A random-row read, for the benchmark's memory-bandwidth bound.
    """
    total = np.float32(0.0)
    width = table.shape[1]
    for i in range(rows.shape[0]):
        row = table[rows[i]]
        for c in range(width):
            total += row[c]
    return total
