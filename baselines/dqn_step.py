"""The lean DQN loop's gradient step as one compiled pass over the runs.

A gradient step of R independent DQN runs touches, per run, its first layer's rows (on nres),
its dense layers, their Adam moments and their targets: a few MB per run, far more than a
core's cache over R = 25 runs. Batched torch calls pass over all R runs once per operation
(about 30 passes a step), so each pass fetches every run's tensors again. :func:`learn_steps`
instead makes one run's gradient steps, then the next run's, while the run's tensors stay in
cache:

1. Forward: the online network on the minibatch's states and next states (one product per
   layer over both), the target network on the next states. On nres the first layer is
   :mod:`~neorl_torch.baselines.dqn_lazy`'s row sums, the target rows the next states read
   caught up first (lazy soft target updates).
2. The double-DQN target ``y = r + gamma^repeat Q_target(s', argmax_a Q_online(s', a))`` and the
   Huber loss's gradient, averaged over the run's samples (each run's gradient is its own, as
   ``loss.mean(1).sum()`` gives).
3. Backward through the dense layers (ReLU masks from the forward's activations).
4. ``torch.optim.Adam``'s update of every dense tensor (its float order: ``lerp`` of the first
   moment, ``mul`` then ``addcmul`` of the second, ``addcdiv`` of the weight) and the soft
   target update ``target + tau (online - target)``; on nres, the first layer's lazy Adam rows
   (``dqn_lazy``), or with ``first_layer: exact`` Adam and the soft update over all its rows.

The matrix products are BLAS ``sgemm`` calls (:mod:`~neorl_torch.baselines._sgemm`: MKL's where
torch carries it, scipy's OpenBLAS for the action values' narrow products), one thread.
Floats are summed in other orders than torch's batched calls, so runs agree with the batched
loop in distribution, not bit for bit (``docs/dqn-tuning.md`` compares them).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg.cython_blas  # noqa: F401  (loaded now, for threadpoolctl to size its pool)
import torch
from numba import njit
from numba.typed import List

from neorl_torch.baselines._sgemm import sgemm
from neorl_torch.baselines.dqn_lazy import BETAS, EPS, _prefetch, catch_up_all, rows_forward
from neorl_torch.kernel_flags import NO_NAN_INF as _NO_NAN_INF

#: The floats' shortcuts: neoRL's kernels' (no NaN, no inf, no signed zeros). No "contract":
#: fused multiply-adds would give other bits on CPUs with FMA than on those without, and none
#: here is worth it (the products are BLAS calls, whose code path neorl_torch.code_paths pins).
_FAST = _NO_NAN_INF
#: Samples ahead whose first-layer rows are prefetched while one sample's rows are summed.
AHEAD = 1
#: Digest of the package modules these kernels compile in (numba's cache sees only this file):
#: tests/test_kernel_cache.py holds it to their sources, so an edit there recompiles these.
KERNEL_DEPENDENCIES_SHA256 = "9154e47c9a64bfb7"


@njit(inline="always", fastmath=_FAST, error_model="numpy")
def _adam(p, g, m, v, tr, size, bc2_sqrt, a1, beta2, a2, eps, tau):  # pragma: no cover
    """``torch.optim.Adam``'s step of flat ``p`` with gradient ``g``, then its soft update."""
    for i in range(p.shape[0]):
        gi = g[i]
        mi = m[i] + a1 * (gi - m[i])
        vi = v[i] * beta2 + a2 * (gi * gi)
        m[i] = mi
        v[i] = vi
        p[i] = p[i] - size * (mi / (np.sqrt(vi) / bc2_sqrt + eps))
    if tau > 0.0:  # a loop of its own: a branch in the loop above keeps it from vectorising
        for i in range(p.shape[0]):
            tr[i] = tr[i] + tau * (p[i] - tr[i])


@njit(inline="always", fastmath=_FAST, error_model="numpy")
def _rows_sum(index, value, k, r, i, weight, base, bias, b, out, o):  # pragma: no cover
    """``out[o] = sum_j value[k, r, i, j] weight[base + index[k, r, i, j]] + bias[b]``.

    Indexed in place, with no row views: in numba each view of an array takes and drops a
    reference (two atomic operations), which in these loops cost more than the sums.
    """
    H = out.shape[1]
    for h in range(H):
        out[o, h] = bias[b, h]
    for j in range(index.shape[3]):
        row = base + index[k, r, i, j]
        v = value[k, r, i, j]
        for h in range(H):
            out[o, h] += v * weight[row, h]


@njit(inline="always", fastmath=_FAST, error_model="numpy")
def _dense(x, weight, bias, out, relu):  # pragma: no cover - compiled
    """``out = x @ weight.T + bias`` [M, out], ReLU'd in place if ``relu``."""
    sgemm(x, weight, out, False, True)
    for i in range(out.shape[0]):
        row = out[i]
        for j in range(row.shape[0]):
            z = row[j] + bias[j]
            row[j] = z if (not relu or z > 0.0) else np.float32(0.0)


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _run_step(r, k, x, index, value, actions, rewards, gamma, double_dqn,
              weights, biases, w_moments, b_moments, w_targets, b_targets,
              first, first_moments, first_target, synced, first_bias, first_bias_moments,
              first_bias_target, lazy, step, size, bc2, lazy_size, tau,
              acts, acts_target, grads_out, grad_weights, grad_biases, scratch, marked,
              read, stats, dueling, q_on, q_tg):  # pragma: no cover - compiled
    """Gradient step ``k`` of :func:`learn_steps` for run ``r`` (``step``: steps before it)."""
    N = actions.shape[2]
    L = len(weights)
    sparse = index.shape[0] > 0
    beta1, beta2 = BETAS
    a1 = np.float32(1.0 - beta1)
    a2 = np.float32(1.0 - beta2)
    b2 = np.float32(beta2)
    e = np.float32(EPS)
    t = np.float32(tau)
    keep = 1.0 - tau
    inv_n = np.float32(1.0 / N)
    D = scratch.shape[0]
    n = index.shape[3]
    H = first.shape[1]
    base = r * D

    # ---- forward: online on the states and next states, target on the next states
    a_on, a_t = acts[0], acts_target[0]
    if sparse:
        if lazy and tau > 0.0:  # the target rows the next states read, brought up to date
            for i in range(N, 2 * N):
                if i + AHEAD < 2 * N:  # a later sample's rows on their way meanwhile
                    for j in range(n):
                        _prefetch(first, base + index[k, r, i + AHEAD, j])
                        _prefetch(first_target, base + index[k, r, i + AHEAD, j])
                for j in range(n):
                    row = base + index[k, r, i, j]
                    gap = step - synced[row]
                    if gap > 0:  # its online row stood still: the closed form of gap updates
                        f = np.float32(keep**gap)
                        for h in range(H):
                            first_target[row, h] = first[row, h] + f * (
                                first_target[row, h] - first[row, h])
                        synced[row] = step
        for i in range(2 * N):
            if i + AHEAD < N:
                for j in range(n):
                    _prefetch(first, base + index[k, r, i + AHEAD, j])
            _rows_sum(index, value, k, r, i, first, base, first_bias, r, a_on, i)
        for i in range(N):
            _rows_sum(index, value, k, r, N + i, first_target, base, first_bias_target, r,
                      a_t, i)
        for i in range(2 * N):
            for h in range(a_on.shape[1]):
                a_on[i, h] = max(a_on[i, h], np.float32(0.0))
        for i in range(N):
            for h in range(a_t.shape[1]):
                a_t[i, h] = max(a_t[i, h], np.float32(0.0))
    else:
        a_on[:, :] = x[k, r]
        a_t[:, :] = x[k, r, N:]
    for layer in range(L):
        _dense(acts[layer], weights[layer][r], biases[layer][r], acts[layer + 1], layer < L - 1)
        _dense(acts_target[layer], w_targets[layer][r], b_targets[layer][r],
               acts_target[layer + 1], layer < L - 1)

    # ---- the Huber loss's gradient at the action values (mean over the run's samples)
    q, q_target = acts[L], acts_target[L]
    dq = grads_out[L - 1]
    if dueling:  # the output layer gives V, then A advantages: Q = V + A - mean(A)
        q, q_target = q_on, q_tg
        _dueling_q(acts[L], q)
        _dueling_q(acts_target[L], q_target)
        dq = q_tg  # scratch for dQ; its rows are read after their target values
    A = q.shape[1]
    loss_sum, abs_sum = 0.0, 0.0
    for i in range(N):
        if double_dqn:
            best = 0
            for b in range(1, A):
                if q[N + i, b] > q[N + i, best]:
                    best = b
            next_value = q_target[i, best]
        else:
            next_value = q_target[i, 0]
            for b in range(1, A):
                next_value = max(next_value, q_target[i, b])
        y = rewards[k, r, i] + np.float32(gamma) * next_value
        a = actions[k, r, i]
        error = q[i, a] - y
        for b in range(A):
            dq[i, b] = np.float32(0.0)
        if abs(error) < 1.0:
            loss_sum += 0.5 * error * error
            dq[i, a] = error * inv_n
        else:
            loss_sum += abs(error) - 0.5
            dq[i, a] = (np.float32(1.0) if error > 0 else np.float32(-1.0)) * inv_n
        abs_sum += abs(error)
        if dueling:  # dQ(a) at V, and at A(b): dQ(a) (1[a = b] - 1 / A)
            dz = grads_out[L - 1]
            g = dq[i, a]
            dz[i, 0] = g
            for b in range(A):
                dz[i, 1 + b] = -g / np.float32(A)
            dz[i, 1 + a] += g
    stats[k, r, 0] = loss_sum
    stats[k, r, 1] = abs_sum

    # ---- backward through the dense layers (the states' rows only)
    for layer in range(L - 1, -1, -1):
        dz = grads_out[layer]
        inputs = acts[layer][:N]
        sgemm(dz, inputs, grad_weights[layer], True, False)
        gb = grad_biases[layer]
        gb[:] = 0.0
        for i in range(N):
            for j in range(gb.shape[0]):
                gb[j] += dz[i, j]
        if layer > 0 or sparse:  # the gradient at this layer's input, through its ReLU
            below = grads_out[layer - 1] if layer > 0 else grads_out[L]
            sgemm(dz, weights[layer][r], below, False, False)
            for i in range(N):
                for j in range(below.shape[1]):
                    if inputs[i, j] <= 0.0:
                        below[i, j] = np.float32(0.0)

    # ---- Adam and the soft target updates of the dense tensors
    for layer in range(L):
        _adam(weights[layer][r].reshape(-1), grad_weights[layer].reshape(-1),
              w_moments[2 * layer][r].reshape(-1), w_moments[2 * layer + 1][r].reshape(-1),
              w_targets[layer][r].reshape(-1), size, bc2, a1, b2, a2, e, t)
        _adam(biases[layer][r], grad_biases[layer], b_moments[2 * layer][r],
              b_moments[2 * layer + 1][r], b_targets[layer][r], size, bc2, a1, b2, a2, e, t)
    if not sparse:
        return

    # ---- nres first layer: its bias (Adam), its weight's rows (lazy Adam, or all rows)
    dz = grads_out[L]
    H = dz.shape[1]
    gb = grad_biases[L]
    gb[:] = 0.0
    for i in range(N):
        for h in range(H):
            gb[h] += dz[i, h]
    _adam(first_bias[r], gb, first_bias_moments[0, r], first_bias_moments[1, r],
          first_bias_target[r], size, bc2, a1, b2, a2, e, t)
    for i in range(N):
        go = dz[i]
        for j in range(n):
            feature = index[k, r, i, j]
            marked[feature] = True
            v = value[k, r, i, j]
            grad_row = scratch[feature]
            for h in range(H):
                grad_row[h] += v * go[h]
    if lazy:
        count = 0
        for feature in range(D):
            if marked[feature]:
                read[count] = feature
                count += 1
                marked[feature] = False
        for c in range(count):
            if c + 2 < count:  # a later row's moments and target on their way meanwhile
                _prefetch(first_moments[0], base + read[c + 2])
                _prefetch(first_moments[1], base + read[c + 2])
                _prefetch(first_target, base + read[c + 2])
            feature = read[c]
            row = base + feature
            gap = step - synced[row]
            if tau > 0.0 and gap > 0:  # the target row catches up, then this step's update
                f = np.float32(keep**gap)
                for h in range(H):
                    first_target[row, h] = first[row, h] + f * (
                        first_target[row, h] - first[row, h])
            for h in range(H):  # SparseAdam's update of the row (as dqn_lazy.sparse_adam_rows)
                gh = scratch[feature, h]
                mh = first_moments[0, row, h] + (gh - first_moments[0, row, h]) * a1
                vh = first_moments[1, row, h] + (gh * gh - first_moments[1, row, h]) * a2
                first_moments[0, row, h] = mh
                first_moments[1, row, h] = vh
                first[row, h] = first[row, h] - lazy_size * (mh / (np.sqrt(vh) + e))
                scratch[feature, h] = np.float32(0.0)
            if tau > 0.0:
                for h in range(H):
                    first_target[row, h] = first_target[row, h] + t * (
                        first[row, h] - first_target[row, h])
            synced[row] = step + 1
    else:
        for feature in range(D):
            row = base + feature
            _adam(first[row], scratch[feature], first_moments[0, row], first_moments[1, row],
                  first_target[row], size, bc2, a1, b2, a2, e, t)
            marked[feature] = False
            scratch[feature, :] = 0.0


@njit(inline="always", fastmath=_FAST, error_model="numpy")
def _dueling_q(out, q):  # pragma: no cover - compiled
    """``q[i, b] = out[i, 0] + out[i, 1 + b] - mean_c out[i, 1 + c]`` (a dueling head)."""
    A = q.shape[1]
    for i in range(q.shape[0]):
        mean = np.float32(0.0)
        for b in range(A):
            mean += out[i, 1 + b]
        mean = mean / np.float32(A)
        for b in range(A):
            q[i, b] = out[i, 0] + out[i, 1 + b] - mean


@njit(cache=True, error_model="numpy")
def _hard_update(r, weights, biases, w_targets, b_targets, first, first_target, synced,
                 first_bias, first_bias_target, step):  # pragma: no cover - compiled
    """Run ``r``'s target tensors become its online ones (a hard target update at ``step``)."""
    for layer in range(len(weights)):
        w_targets[layer][r][:] = weights[layer][r]
        b_targets[layer][r][:] = biases[layer][r]
    if first.shape[0] > 0:
        D = first.shape[0] // first_bias.shape[0]
        first_target[r * D:(r + 1) * D] = first[r * D:(r + 1) * D]
        synced[r * D:(r + 1) * D] = step
        first_bias_target[r][:] = first_bias[r]


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def learn_steps(x, index, value, actions, rewards, gamma, double_dqn,
                weights, biases, w_moments, b_moments, w_targets, b_targets,
                first, first_moments, first_target, synced, first_bias, first_bias_moments,
                first_bias_target, lazy, step, step_sizes, bc2_sqrts, lazy_step_sizes, tau,
                hard_every, acts, acts_target, grads_out, grad_weights, grad_biases, scratch,
                marked, read, stats, dueling, q_on, q_tg):  # pragma: no cover - compiled
    """K gradient steps of R runs' Q-networks in place: run by run, each run's K in a row.

    The K steps of a run are its next K in order (the same as K calls of one step over all
    runs, since the runs are independent); doing them in a row keeps the run's rows in cache.
    Shapes: K steps, R runs, N samples, n active inputs (nres), D first-layer rows per run
    (nres), H first-layer width, L dense layers.

    Args:
        x (float32 [K, R, 2N, D_in]): vector: each step's inputs, the minibatch's states then
            its next states (nres: shape [0, 0, 0, 0]).
        index (int64 [K, R, 2N, n]): nres: the states' then the next states' active inputs
            (vector: shape [0, 0, 0, 0]).
        value (float32 [K, R, 2N, n]): their values.
        actions (int64 [K, R, N]): the decisions taken.
        rewards (float32 [K, R, N]): their (discounted) rewards.
        gamma (float): the decision's discount (``gamma ** action_repeat``).
        double_dqn (bool): the online networks choose the next action, the targets value it.
        weights (list of L float32 [R, out, in]): the dense layers' weights, first to output.
        biases (list of L float32 [R, out]): their biases.
        w_moments (list of 2 L float32 [R, out, in]): Adam's first and second moment of each
            layer's weight (first, second, first, ...).
        b_moments (list of 2 L float32 [R, out]): the same of the biases.
        w_targets (list of L float32 [R, out, in]): the target network's weights.
        b_targets (list of L float32 [R, out]): its biases.
        first (float32 [R * D, H]): nres: the first weight's rows ([0, 0] on vector).
        first_moments (float32 [2, R * D, H]): their Adam moments.
        first_target (float32 [R * D, H]): their target rows.
        synced (int64 [R * D]): the step each target row is up to date at (lazy soft updates).
        first_bias (float32 [R, H]): nres: the first layer's bias (Adam as the dense tensors).
        first_bias_moments (float32 [2, R, H]): its moments.
        first_bias_target (float32 [R, H]): its target.
        lazy (bool): nres: the first weight learns lazily (else Adam over all its rows).
        step (int): gradient steps made before these.
        step_sizes (float64 [K]): Adam's ``lr / (1 - beta1^t)`` at t = step + 1 ... step + K.
        bc2_sqrts (float64 [K]): Adam's ``sqrt(1 - beta2^t)``.
        lazy_step_sizes (float64 [K]): lazy Adam's ``lr sqrt(1 - beta2^t) / (1 - beta1^t)``.
        tau (float): soft target update rate; 0: none.
        hard_every (int): hard target update after every this many steps (0: none).
        acts (list of L + 1 float32 [2N, width]): scratch, each dense layer's input on the
            online network (the action values last).
        acts_target (list of L + 1 float32 [N, width]): the same on the target network.
        grads_out (list of L + 1 float32 [N, width]): scratch, the loss's gradient at each
            dense layer's output, and last at the nres first layer's pre-activations.
        grad_weights (list of L float32 [out, in]): scratch, one run's weight gradients.
        grad_biases (list of L + 1 float32 [out]): its bias gradients (the last: the nres
            first layer's).
        scratch (float32 [D, H]): nres: zero; left zero (one run's first-weight gradient).
        marked (bool [D]): clear; left clear.
        read (int64 [D]): scratch.
        stats (float64 [K, R, 2], out): per step and run, the sums over its samples of the
            Huber loss and of ``|Q(s, a) - y|``.
        dueling (bool): the output layer is a dueling head (1 + A units: V, then A
            advantages; Q = V + A - mean(A)); else its A units are the action values.
        q_on (float32 [2N, A]): scratch (dueling), the online action values.
        q_tg (float32 [N, A]): scratch (dueling), the target's.
    """
    K, R = actions.shape[:2]
    for r in range(R):
        for k in range(K):
            _run_step(r, k, x, index, value, actions, rewards, gamma, double_dqn,
                      weights, biases, w_moments, b_moments, w_targets, b_targets,
                      first, first_moments, first_target, synced, first_bias,
                      first_bias_moments, first_bias_target, lazy, step + k,
                      np.float32(step_sizes[k]), np.float32(bc2_sqrts[k]),
                      np.float32(lazy_step_sizes[k]), tau, acts, acts_target, grads_out,
                      grad_weights, grad_biases, scratch, marked, read, stats, dueling,
                      q_on, q_tg)
            if hard_every > 0 and (step + k + 1) % hard_every == 0:
                _hard_update(r, weights, biases, w_targets, b_targets, first, first_target,
                             synced, first_bias, first_bias_target, step + k + 1)


class FusedLearner:
    """The state, Adam's moments and scratch of :func:`learn_steps` for R runs' Q-networks.

    Works in place on the networks' own tensors (the acting forward reads them): the online
    parameters ``online`` and their target copies ``target`` (:meth:`LeanQ.parameters` order),
    with Adam's moments kept here.

    Args:
        online (list[Tensor]): the online parameters; nres: first weight [R, D, H] and bias
            [R, H], then (weight [R, out, in], bias [R, out]) per dense layer.
        target (list[Tensor]): their target copies, the same shapes.
        sparse (bool): nres input (first layer of rows); else every layer is dense.
        lazy (bool): nres: the first layer learns lazily (``first_layer: lazy``).
        batch_size (int): N, samples per run and step.
        lr (float): Adam's learning rate; tau (float): soft target rate (0: none).
        hard_every (int): hard target update every this many gradient steps (0: none).
        gamma (float): the transition's discount; double_dqn (bool): double-DQN targets.
        dueling (bool): the last layer is a dueling head (1 + A outputs: V, then A).
    """

    def __init__(self, online: list[torch.Tensor], target: list[torch.Tensor], sparse: bool,
                 lazy: bool, batch_size: int, lr: float, tau: float, hard_every: int,
                 gamma: float, double_dqn: bool, dueling: bool = False) -> None:
        self.online, self.target = online, target
        self.dueling = dueling
        self.hard_every = hard_every
        self.sparse, self.lazy = sparse, lazy
        self.lr, self.tau, self.gamma, self.double_dqn = lr, tau, gamma, double_dqn
        self.step = 0
        self.moments = [(torch.zeros_like(p), torch.zeros_like(p)) for p in online]
        arrays = [p.detach().numpy() for p in online]
        targets = [t.numpy() for t in target]
        moments = [(m.numpy(), v.numpy()) for m, v in self.moments]
        dense = range(2, len(online), 2) if sparse else range(0, len(online), 2)
        self.weights, self.biases = List([arrays[i] for i in dense]), List(
            [arrays[i + 1] for i in dense])
        self.w_targets = List([targets[i] for i in dense])
        self.b_targets = List([targets[i + 1] for i in dense])
        self.w_moments = List([m for i in dense for m in moments[i]])
        self.b_moments = List([m for i in dense for m in moments[i + 1]])
        N = batch_size
        widths = [w.shape[2] for w in self.weights] + [self.weights[-1].shape[1]]
        self.acts = List([np.zeros((2 * N, w), np.float32) for w in widths])
        self.acts_target = List([np.zeros((N, w), np.float32) for w in widths])
        self.grads_out = List([np.zeros((N, w), np.float32) for w in widths[1:]]
                              + [np.zeros((N, widths[0]), np.float32)])
        self.grad_weights = List([np.zeros(w.shape[1:], np.float32) for w in self.weights])
        self.grad_biases = List([np.zeros(b.shape[1:], np.float32) for b in self.biases]
                                + [np.zeros(widths[0], np.float32)])
        A = widths[-1] - 1 if dueling else widths[-1]  # the actions
        self.q_on, self.q_tg = np.zeros((2 * N, A), np.float32), np.zeros((N, A), np.float32)
        R = online[0].shape[0]
        self._no_inputs = np.zeros((0, 0, 0, 0), np.float32)
        self._no_index = np.zeros((0, 0, 0, 0), np.int64)
        if sparse:
            R, D, H = online[0].shape
            self.first = arrays[0].reshape(R * D, H)
            self.first_target = targets[0].reshape(R * D, H)
            self.first_moments = np.stack([m.reshape(R * D, H) for m in moments[0]])
            # the moments as one [2, R * D, H] array, viewed back as the two tensors
            self.moments[0] = tuple(torch.from_numpy(m).view(R, D, H)
                                    for m in self.first_moments)
            self.first_bias, self.first_bias_target = arrays[1], targets[1]
            self.first_bias_moments = np.stack(moments[1])
            self.moments[1] = tuple(torch.from_numpy(m) for m in self.first_bias_moments)
            self.synced = np.zeros(R * D, np.int64)
            self.scratch = np.zeros((D, H), np.float32)
            self.marked = np.zeros(D, bool)
            self.read = np.zeros(D, np.int64)
        else:
            self.first = self.first_target = np.zeros((0, 0), np.float32)
            self.first_moments = np.zeros((2, 0, 0), np.float32)
            self.first_bias = self.first_bias_target = np.zeros((0, 0), np.float32)
            self.first_bias_moments = np.zeros((2, 0, 0), np.float32)
            self.synced = np.zeros(0, np.int64)
            self.scratch = np.zeros((0, 0), np.float32)
            self.marked = np.zeros(0, bool)
            self.read = np.zeros(0, np.int64)

    def learn(self, inputs: Any, actions: torch.Tensor, rewards: torch.Tensor) -> np.ndarray:
        """K gradient steps on K minibatches; returns their loss sums [K, R, 2] (``stats``).

        Args:
            inputs: nres: (index, value) [K, R, 2N, n]; vector: inputs [K, R, 2N, D_in] (each
                minibatch's states then its next states).
            actions (LongTensor [K, R, N]): the decisions taken.
            rewards (Tensor [K, R, N]): their (discounted) rewards.
        """
        K, R = actions.shape[:2]
        t = self.step + 1 + np.arange(K, dtype=np.float64)
        beta1, beta2 = BETAS
        bc1, bc2 = 1 - beta1**t, 1 - beta2**t
        if self.sparse:
            index, value = (np.ascontiguousarray(a.numpy()) for a in inputs)
            x = self._no_inputs
        else:
            x = np.ascontiguousarray(inputs.numpy())
            index, value = self._no_index, self._no_inputs
        stats = np.zeros((K, R, 2))
        learn_steps(x, index, value, np.ascontiguousarray(actions.numpy()),
                    np.ascontiguousarray(rewards.numpy()), self.gamma, self.double_dqn,
                    self.weights, self.biases, self.w_moments, self.b_moments, self.w_targets,
                    self.b_targets, self.first, self.first_moments, self.first_target,
                    self.synced, self.first_bias, self.first_bias_moments,
                    self.first_bias_target, self.lazy, self.step, self.lr / bc1, np.sqrt(bc2),
                    self.lr * np.sqrt(bc2) / bc1, self.tau, self.hard_every, self.acts,
                    self.acts_target, self.grads_out, self.grad_weights, self.grad_biases,
                    self.scratch, self.marked, self.read, stats, self.dueling, self.q_on,
                    self.q_tg)
        self.step += K
        return stats

    def first_layer(self, x: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """nres: the online first layer's pre-activations [R, M, H] of (index, value) [R, M, n]."""
        index, value = x
        R, D, H = self.online[0].shape
        out = torch.empty(R, index.shape[1], H)
        rows_forward(np.ascontiguousarray(index.numpy()), np.ascontiguousarray(value.numpy()),
                     self.first, D, self.first_bias, out.numpy())
        return out

    def optimizer(self) -> torch.optim.Adam:
        """A ``torch.optim.Adam`` over the online parameters holding this learner's state.

        Its ``state`` (step, exp_avg, exp_avg_sq per parameter; empty before the first step)
        is what an agent file saves, and what the Collector loop's learner resumes from.
        """
        optimizer = torch.optim.Adam(self.online, lr=self.lr)
        if self.step:
            for p, (m, v) in zip(self.online, self.moments, strict=True):
                optimizer.state[p] = {"step": torch.tensor(float(self.step)), "exp_avg": m,
                                      "exp_avg_sq": v}
        return optimizer

    def sync(self) -> None:
        """Bring every lazy target row up to date (before the target is saved or read whole)."""
        if not (self.sparse and self.lazy and self.tau > 0):
            return
        catch_up_all(self.first, self.first_target, self.synced, self.step, self.tau)
