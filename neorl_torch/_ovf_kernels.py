"""Fused CPU kernels (numba) for the OVF layer's two hot paths: TD learning and behaviour.

As tensor operations, one TD update is a chain of ~25 small gathers, reductions and scatters per
feature block, and runs far below memory bandwidth on a CPU. These loops do the same arithmetic in
one pass per transition, in parallel over runs (each run owns its own weights, so threads never
share a write). ``neorl_torch.ovf`` keeps a pure-torch implementation of the same maths, which the
tests compare against these kernels and which runs wherever numba is missing.

Weights are ``W [R, P]`` float32, one row per run; feature block j lives at ``offset[j]`` of a
row as ``[F_j, A, width_j]`` and covers OVFs ``k0[j] .. k0[j] + width_j``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True)
def td_batch(
    W, phi, actions, next_phi, valid, alpha, gamma,
    f0, width, k0, offset, inv_reads, num_actions, num_ovfs, num_nav, overlapping, abs_error,
):  # pragma: no cover - compiled
    """Q-learning over T consecutive steps of S streams for every run, in time order.

    Args:
        W (float32 [R, P]): weights, updated in place.
        phi, next_phi (int64 [R, T, S, n]): active features at x and x'.
        actions (int64 [R, T]); valid (bool [R, T, S]).
        overlapping (bool): some OVF reads several blocks (all-maps, extra maps); otherwise
            each block's row holds its OVFs' whole value and the max is taken row by row.
        abs_error (float64 [R], out): sum of |delta| over valid transitions and OVFs.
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
                            row = base + b * wj
                            for c in range(wj):
                                q_next[b, kj + c] += w[row + c]
                    for k in range(K):
                        best = q_next[0, k]
                        for b in range(1, A):
                            best = max(best, q_next[b, k])
                        d[k] = gamma * best
                else:
                    for j in range(n):
                        wj, kj = width[j], k0[j]
                        base = offset[j] + (next_phi[r, t, s, j] - f0[j]) * A * wj
                        for c in range(wj):
                            best = w[base + c]
                            for b in range(1, A):
                                best = max(best, w[base + b * wj + c])
                            d[kj + c] = gamma * best
                for i in range(num_nav):
                    d[next_phi[r, t, s, i]] = 1.0  # x' reached tile k: the OVF ends
                for j in range(n):
                    wj, kj = width[j], k0[j]
                    base = offset[j] + ((phi[r, t, s, j] - f0[j]) * A + a) * wj
                    for c in range(wj):
                        d[kj + c] -= w[base + c]
            for s in range(S):
                if not valid[r, t, s]:
                    continue
                d = delta[s]
                for k in range(K):
                    err += abs(d[k])
                for j in range(n):
                    wj, kj = width[j], k0[j]
                    base = offset[j] + ((phi[r, t, s, j] - f0[j]) * A + a) * wj
                    for c in range(wj):
                        w[base + c] += alpha * inv_reads[kj + c] * d[kj + c]
        abs_error[r] = err


@njit(parallel=True, cache=True)
def desire_weighted_values(
    W, phi, tiles, desire, f0, width, k0, offset, tile_blocks, num_actions, out,
):  # pragma: no cover - compiled
    """``out[r, a] = sum over s, d of desire[r, s, d] * Q_{tiles[r, s, d]}(x_{r, s}, a)``.

    Entries with zero desire are skipped: only desired OVFs are evaluated.

    Args:
        W (float32 [R, P]); phi (int64 [R, S, n]); tiles (int64 [R, S, D]);
        desire (float32 [R, S, D]); tile_blocks (int64 [K, L]): blocks reading OVF k, -1 padded.
        out (float32 [R, A], out).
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
