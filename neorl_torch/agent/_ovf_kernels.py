"""Fused CPU kernels (numba) for the OVF layer's two hot paths: TD learning and behaviour.

As tensor operations, one TD update is a chain of ~25 small gathers, reductions and scatters per
feature block, and runs far below memory bandwidth on a CPU. These loops do the same arithmetic in
one pass per transition, in parallel over runs (each run owns its own weights, so threads never
share a write). ``neorl_torch.agent.ovf`` keeps a pure-torch implementation of the same maths,
which the tests compare against these kernels and which runs wherever numba is missing.

Weights are ``W [R, P]`` float32, one row per run; the row of feature f of run r, ``[A, width_j]``
for f in feature block j (OVFs ``k0[j] .. k0[j] + width_j``), starts at ``W[r, rows[r, f]]``
(``rows [R, F]`` int64: fixed in the dense layout; in the sparse one a feature not yet written
points at the zero row at 0, and :func:`store_rows` appends the rows an update will write).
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
    W, rows, phi, actions, next_phi, valid, alpha, gamma,
    width, k0, inv_reads, num_actions, num_ovfs, num_nav, overlapping, abs_error,
    counts, count_step,
):  # pragma: no cover - compiled
    """Q-learning over T consecutive steps of S streams for every run, in time order.

    Args:
        W (float32 [R, P]): weights, one row per run, updated in place.
        rows (int64 [R, F]): where each feature's row starts in ``W[r]``; every feature of a
            valid transition's x has its own row (not the zero row) before the call.
        phi (int64 [R, T, S, n]): active features at x, one per feature block.
        actions (int64 [R, T]): action taken in each run at each step (shared by its streams).
        next_phi (int64 [R, T, S, n]): active features at x'; its first ``num_nav`` entries (the
            navigation map's) are the tiles x' lies in.
        valid (bool [R, T, S]): transitions to learn from (False across a reset).
        alpha (float32): step size.
        gamma (float32): discount.
        width (int64 [n]): number of OVFs that read each block.
        k0 (int64 [n]): first OVF that reads each block.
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
                        base = rows[r, next_phi[r, t, s, j]]
                        for b in range(A):
                            q = q_next[b, kj : kj + wj]
                            row = w[base + b * wj : base + (b + 1) * wj]
                            for c in range(wj):
                                q[c] += row[c]
                    _row_max(q_next.reshape(A * K), 0, K, A, gamma, d)
                else:
                    for j in range(n):
                        wj, kj = width[j], k0[j]
                        base = rows[r, next_phi[r, t, s, j]]
                        _row_max(w, base, wj, A, gamma, d[kj : kj + wj])
                for i in range(num_nav):
                    d[next_phi[r, t, s, i]] = 1.0  # x' reached tile k: the OVF ends
                for j in range(n):
                    wj, kj = width[j], k0[j]
                    base = rows[r, phi[r, t, s, j]] + a * wj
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
                    base = rows[r, phi[r, t, s, j]] + a * wj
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
    W, rows, phi, tiles, desire, width, k0, tile_blocks, num_actions, out,
):  # pragma: no cover - compiled
    """``out[r, a] = sum over s, d of desire[r, s, d] * Q_{tiles[r, s, d]}(x_{r, s}, a)``.

    Entries with zero desire are skipped: only desired OVFs are evaluated.

    Args:
        W (float32 [R, P]): weights, one row per run.
        rows (int64 [R, F]): where each feature's row starts in ``W[r]``.
        phi (int64 [R, S, n]): active features of each stream's point, one per feature block.
        tiles (int64 [R, S, D]): the OVFs (tiles) with desire; repeats add up.
        desire (float32 [R, S, D]): the desire of each entry.
        width (int64 [n]): number of OVFs that read each block.
        k0 (int64 [n]): first OVF that reads each block.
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
                    base = rows[r, phi[r, s, j]] + (k - k0[j])
                    for a in range(A):
                        out[r, a] += v * w[base + a * wj]


@njit(parallel=True, cache=True)
def store_rows(rows, used, phi, valid, row_length, capacity, need):  # pragma: no cover - compiled
    """Sparse storage: a row (zeros) for every feature a TD update of these transitions writes.

    Per run, the features at x of the valid transitions that still point at the zero row get
    rows appended at ``used[r]``, in feature order (as the torch reference appends them), if they
    fit in ``capacity``; a run they do not fit is left as it was.

    Args:
        rows (int64 [R, F]): where each feature's row starts (0: the zero row), updated.
        used (int64 [R]): weights in use per run (the next row starts there), updated.
        phi (int64 [R, T, S, n]): active features at x.
        valid (bool [R, T, S]): transitions learned from.
        row_length (int64 [F]): length of each feature's row (A * width of its block).
        capacity (int): weights the pool holds per run.
        need (int64 [R], out): weights run r needs with its new rows (above ``capacity``: grow
            the pool and call again).
    """
    R, T, S, n = phi.shape
    for r in prange(R):
        new = np.empty(T * S * n, dtype=np.int64)
        count = 0
        for t in range(T):
            for s in range(S):
                if valid[r, t, s]:
                    for j in range(n):
                        f = phi[r, t, s, j]
                        if rows[r, f] == 0:
                            new[count] = f
                            count += 1
        features = np.unique(new[:count])
        end = used[r]
        for f in features:
            end += row_length[f]
        need[r] = end
        if end <= capacity:
            end = used[r]
            for f in features:
                rows[r, f] = end
                end += row_length[f]
            used[r] = end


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
