"""The DQN baseline's lazy first layer: lazy Adam and lazy soft target updates of its rows.

On the NRES input (``observation: nres``) the first layer is R x 1508 rows of ``hidden`` weights
and a minibatch of 64 reads about 37 % of them (the coarse resolutions' few tiles every time, the
fine ones' rarely). Dense Adam and the dense soft target update pass over every row at every
gradient step; with ``first_layer: lazy`` (the default) only the rows the step reads are touched:

- **Lazy Adam** (the update of ``torch.optim.SparseAdam``): a row the minibatch reads (its
  gradient may be 0) updates its moments and moves; a row it does not read keeps its weights and
  its moments. The bias correction counts every gradient step (SparseAdam's ``step``).
- **Lazy soft target update.** While an online row does not change, n soft updates of its target
  row, ``target <- target + tau (online - target)``, give in closed form
  ``target = online + (1 - tau)^n (target_then - online)``. Each row keeps the step it was last
  brought up to date at; a row is caught up when the target network's forward reads it (the rows
  of the minibatch's next states), before its online row changes (the rows the step's gradient
  reads, then updated as eagerly), and for all rows at once by :meth:`LazyFirstLayer.sync` (before
  the target network is saved or read whole). The target network seen by every forward is
  therefore the eager one, to float32 rounding.

The compiled kernels work on the ``[R * D, H]`` views of the weights; ``sparse_adam_rows`` is
the same lazy Adam in torch, on any device (the torchrl loop's, and the tests' reference).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from neorl_torch.agent._ovf_kernels import _FAST

#: Adam's defaults (``torch.optim.Adam`` and ``SparseAdam``), which the DQN baseline uses.
BETAS = (0.9, 0.999)
EPS = 1e-8


@intrinsic
def _prefetch(typingctx, array, row):  # pragma: no cover - compiled
    """Ask the CPU to bring row ``row`` of a 2-D C-contiguous array into cache.

    One ``llvm.prefetch`` (read, all cache levels) per 64-byte line of the row; a hint only,
    with no effect on any result.
    """
    sig = types.void(array, row)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        shape = cgutils.unpack_tuple(builder, ary.shape)
        strides = cgutils.unpack_tuple(builder, ary.strides)
        ptr = cgutils.get_item_pointer2(context, builder, data=ary.data, shape=shape,
                                        strides=strides, layout=aryty.layout,
                                        inds=[args[1], context.get_constant(types.intp, 0)],
                                        wraparound=False, boundscheck=False)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
            "llvm.prefetch.p0")
        base = builder.bitcast(ptr, i8p)
        intp = context.get_constant
        # one prefetch per 64-byte line of the row (its stride: the bytes of a row)
        with cgutils.for_range_slice(builder, intp(types.intp, 0), strides[0],
                                     intp(types.intp, 64)) as (offset, _):
            builder.call(fn, [builder.gep(base, [offset]), ir.Constant(i32, 0),
                              ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@njit(inline="always", fastmath=_FAST, error_model="numpy")
def _lazy_row_step(w, g, m, v, tr, gap, keep, a1, a2, size, e, t, tau
                   ):  # pragma: no cover - compiled
    """One row's lazy step, in place: target catch-up, Adam step, soft target update.

    The target row first catches up over the ``gap`` steps the row was not read, then ``w``
    takes one Adam step with gradient ``g`` (left zero), then this step's soft update.
    """
    H = w.shape[0]
    if tau > 0.0 and gap > 0:
        f = np.float32(keep**gap)
        for h in range(H):
            tr[h] = w[h] + f * (tr[h] - w[h])
    for h in range(H):
        gh = g[h]
        mh = m[h] + (gh - m[h]) * a1
        vh = v[h] + (gh * gh - v[h]) * a2
        m[h] = mh
        v[h] = vh
        w[h] = w[h] - size * (mh / (np.sqrt(vh) + e))
        g[h] = np.float32(0.0)
    if tau > 0.0:
        for h in range(H):
            tr[h] = tr[h] + t * (w[h] - tr[h])


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def lazy_adam_rows(weight, grad, exp_avg, exp_avg_sq, marked, target, synced, step, step_size,
                   beta1, beta2, eps, tau):  # pragma: no cover - compiled
    """One lazy Adam step of the ``marked`` rows, then their soft target update.

    Per row: catch its target up to step ``step - 1`` (its online row has not changed since
    ``synced``), SparseAdam's update with the row's gradient (``step_size`` = lr sqrt(1 -
    beta2^step) / (1 - beta1^step)), the soft target update with ``tau`` (none if tau is 0: hard
    target updates), then zero its gradient, unmark it and record ``synced = step``.

    Args:
        weight (float32 [R * D, H]): the online weights.
        grad (float32 [R * D, H]): their gradient (zero outside the rows); zeroed in them.
        exp_avg (float32 [R * D, H]): Adam's first moments.
        exp_avg_sq (float32 [R * D, H]): Adam's second moments.
        marked (bool [R * D], out): the rows the step's minibatch read; unmarked here.
        target (float32 [R * D, H]): the target weights.
        synced (int64 [R * D]): the step each target row is up to date at.
        step (int): this gradient step, counted from 1.
        step_size (float): lr sqrt(1 - beta2^step) / (1 - beta1^step).
        beta1 (float): Adam's first-moment decay.
        beta2 (float): Adam's second-moment decay.
        eps (float): Adam's epsilon (added to the square root of the second moment).
        tau (float): soft target update rate; 0: none (hard target updates).
    """
    keep = 1.0 - tau
    a1 = np.float32(1.0 - beta1)
    a2 = np.float32(1.0 - beta2)
    size = np.float32(step_size)
    e = np.float32(eps)
    t = np.float32(tau)
    for r in range(marked.shape[0]):  # in memory order (the rows come in sample order)
        if not marked[r]:
            continue
        _lazy_row_step(weight[r], grad[r], exp_avg[r], exp_avg_sq[r], target[r],
                       step - 1 - synced[r], keep, a1, a2, size, e, t, tau)
        marked[r] = False
        synced[r] = step


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def backward_lazy_adam(index, value, grad_out, scratch, marked, weight, exp_avg, exp_avg_sq,
                       target, synced, step, step_size, beta1, beta2, eps, tau
                       ):  # pragma: no cover - compiled
    """The first layer's gradient and one lazy Adam step of its rows, run by run.

    Per run r: the gradient of the rows its inputs read, ``sum_i value[r, i, j] grad_out[r, i]``
    added in sample order into ``scratch`` [D, H] (one run's rows, small enough to stay in
    cache), then :func:`lazy_adam_rows`' update of each row read, in memory order, leaving
    ``scratch`` zero and ``marked`` clear.

    Args:
        index (int64 [R, N, n]): active inputs of the minibatch's states.
        value (float32 [R, N, n]): their values.
        grad_out (float32 [R, N, H]): gradient of the first layer's outputs.
        scratch (float32 [D, H]): zero; left zero.
        marked (bool [D]): clear; left clear.
        weight (float32 [R * D, H]): the online weights.
        exp_avg (float32 [R * D, H]): Adam's first moments.
        exp_avg_sq (float32 [R * D, H]): Adam's second moments.
        target (float32 [R * D, H]): the target weights.
        synced (int64 [R * D]): the step each target row is up to date at.
        step (int): this gradient step, counted from 1.
        step_size (float): lr sqrt(1 - beta2^step) / (1 - beta1^step).
        beta1 (float): Adam's first-moment decay.
        beta2 (float): Adam's second-moment decay.
        eps (float): Adam's epsilon.
        tau (float): soft target update rate; 0: none (hard target updates).
    """
    R, N, n = index.shape
    D, H = scratch.shape
    keep = 1.0 - tau
    a1 = np.float32(1.0 - beta1)
    a2 = np.float32(1.0 - beta2)
    size = np.float32(step_size)
    e = np.float32(eps)
    t = np.float32(tau)
    read = np.empty(D, dtype=np.int64)  # the rows run r read, in memory order
    ahead = 1
    for r in range(R):
        for i in range(N):
            go = grad_out[r, i]
            for j in range(n):
                d = index[r, i, j]
                marked[d] = True
                v = value[r, i, j]
                row = scratch[d]
                for h in range(H):
                    row[h] += v * go[h]
        count = 0
        for d in range(D):
            if marked[d]:
                read[count] = d
                count += 1
                marked[d] = False
        for c in range(count):
            if c + ahead < count:  # a later row's four arrays on their way meanwhile
                k = r * D + read[c + ahead]
                _prefetch(weight, k)
                _prefetch(exp_avg, k)
                _prefetch(exp_avg_sq, k)
                _prefetch(target, k)
            d = read[c]
            k = r * D + d
            _lazy_row_step(weight[k], scratch[d], exp_avg[k], exp_avg_sq[k], target[k],
                           step - 1 - synced[k], keep, a1, a2, size, e, t, tau)
            synced[k] = step


@njit(inline="always", fastmath=_FAST, error_model="numpy")
def _catch_up_row(weight, target, synced, row, step, keep):  # pragma: no cover - compiled
    """Bring target row ``row`` up to step ``step`` (``keep = 1 - tau``).

    Its online row has not changed since ``synced[row]``, so the soft updates in between give
    ``target = online + keep^(step - synced) (target - online)``.
    """
    gap = step - synced[row]
    if gap > 0:
        f = np.float32(keep**gap)
        w, tr = weight[row], target[row]
        for h in range(w.shape[0]):
            tr[h] = w[h] + f * (tr[h] - w[h])
        synced[row] = step


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def catch_up_rows(index, num_features, weight, target, synced, step, tau
                  ):  # pragma: no cover - compiled
    """Bring the target rows that inputs ``index`` [R, N, n] read up to step ``step``.

    Row ``r * num_features + index[r, i, j]`` was last synced at ``synced`` and its online row has
    not changed since: ``target = online + (1 - tau)^(step - synced) (target - online)``.
    """
    R, N, n = index.shape
    keep = 1.0 - tau
    for r in range(R):
        for i in range(N):
            for j in range(n):
                _catch_up_row(weight, target, synced, r * num_features + index[r, i, j], step,
                              keep)


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def catch_up_all(weight, target, synced, step, tau):  # pragma: no cover - compiled
    """Bring every target row up to step ``step`` (see :func:`catch_up_rows`)."""
    keep = 1.0 - tau
    for row in range(weight.shape[0]):
        _catch_up_row(weight, target, synced, row, step, keep)


@njit(inline="always", fastmath=_FAST, error_model="numpy")
def _bag(index, value, weight, base, bias, out):  # pragma: no cover - compiled
    """``out = sum_j value[j] weight[base + index[j]]`` then ``+ bias``, in place.

    ``torch.nn.functional.embedding_bag``'s sum (``mode="sum"``, per-sample weights) in its
    order, the bias added after, as :meth:`~neorl_torch.baselines.dqn.LeanQ.first_layer` does.
    """
    H = out.shape[0]
    n = index.shape[0]
    for h in range(H):
        out[h] = np.float32(0.0)
    j = 0
    while j + 4 <= n:  # four rows a pass, added one after another (the same rounding)
        r0, r1 = weight[base + index[j]], weight[base + index[j + 1]]
        r2, r3 = weight[base + index[j + 2]], weight[base + index[j + 3]]
        v0, v1, v2, v3 = value[j], value[j + 1], value[j + 2], value[j + 3]
        for h in range(H):
            out[h] = (((out[h] + v0 * r0[h]) + v1 * r1[h]) + v2 * r2[h]) + v3 * r3[h]
        j += 4
    while j < n:
        row = weight[base + index[j]]
        v = value[j]
        for h in range(H):
            out[h] += v * row[h]
        j += 1
    for h in range(H):
        out[h] += bias[h]


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def rows_forward(index, value, weight, num_features, bias, out):  # pragma: no cover - compiled
    """The first layer's pre-activations ``out`` [R, N, H] of inputs (index, value) [R, N, n].

    ``weight`` is the [R * D, H] view of the weights [R, D, H] (``num_features`` = D) and
    ``bias`` [R, H]; the sums of ``LeanQ.first_layer`` (its ``embedding_bag``), bit for bit.
    """
    R, N, _ = index.shape
    for r in range(R):
        base = r * num_features
        for i in range(N):
            _bag(index[r, i], value[r, i], weight, base, bias[r], out[r, i])


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def learn_forward(index, value, num_now, num_features, weight, target, synced, step, tau, bias,
                  bias_target, out, out_next, out_next_target):  # pragma: no cover - compiled
    """A gradient step's first layers, run by run: target catch-up, then three row sums.

    The items ``num_now ...`` of (index, value) [R, M, n] are the next states of the first
    ``num_now`` (the states). Per run r: the target rows the next states read are caught up
    to ``step`` (:func:`catch_up_rows`; none if tau is 0), then, while run r's rows are in
    cache, ``out`` [R, num_now, H] (online weights, states), ``out_next`` (online weights, next
    states) and ``out_next_target`` (target weights and bias, next states), the sums of
    :func:`rows_forward`. The same bits as :func:`catch_up_rows` then three
    ``LeanQ.first_layer`` calls.
    """
    R, M, n = index.shape
    keep = 1.0 - tau
    for r in range(R):
        base = r * num_features
        if tau > 0.0:
            for i in range(num_now, M):
                if i + 1 < M:
                    for j in range(n):
                        row = base + index[r, i + 1, j]
                        _prefetch(weight, row)
                        _prefetch(target, row)
                for j in range(n):
                    _catch_up_row(weight, target, synced, base + index[r, i, j], step, keep)
        for i in range(num_now):
            if i + 1 < num_now:  # the rows of the next sum on their way meanwhile
                for j in range(n):
                    _prefetch(weight, base + index[r, i + 1, j])
            _bag(index[r, i], value[r, i], weight, base, bias[r], out[r, i])
        for i in range(num_now, M):
            _bag(index[r, i], value[r, i], target, base, bias_target[r],
                 out_next_target[r, i - num_now])
            _bag(index[r, i], value[r, i], weight, base, bias[r], out_next[r, i - num_now])


class LazyFirstLayer:
    """Lazy Adam and lazy soft target updates of a first layer's weight ``[R, D, H]``.

    Args:
        weight (Tensor [R, D, H]): the online weights (a CPU Parameter), updated in place.
        target (Tensor [R, D, H]): the target network's copy, updated in place (lazily).
        lr (float): Adam's learning rate.
        tau (float | None): soft target update rate per step; None: hard target updates (the
            caller copies the weights; :meth:`catch_up` and :meth:`sync` do nothing).

    Attributes:
        step (int): gradient steps done.
        exp_avg, exp_avg_sq (Tensor [R, D, H]): lazy Adam's moments.
    """

    def __init__(self, weight: torch.Tensor, target: torch.Tensor, lr: float,
                 tau: float | None) -> None:
        R, D, H = weight.shape
        self.weight, self.target, self.lr, self.tau = weight, target, lr, tau
        self.num_features = D
        self.step = 0
        self.exp_avg = torch.zeros_like(weight)
        self.exp_avg_sq = torch.zeros_like(weight)
        self._synced = np.zeros(R * D, dtype=np.int64)
        flat = (R * D, H)
        self._views = tuple(t.detach().numpy().reshape(flat) for t in (
            weight, self.exp_avg, self.exp_avg_sq, target))

    def catch_up(self, index: torch.Tensor) -> None:
        """Bring the target rows the inputs ``index`` [R, N, n] read up to date."""
        if self.tau is None:
            return
        weight, _, _, target = self._views
        catch_up_rows(index.numpy(), self.num_features, weight, target, self._synced,
                      self.step, self.tau)

    def forward(self, x: tuple[torch.Tensor, torch.Tensor], num_now: int, bias: torch.Tensor,
                bias_target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """A gradient step's first-layer pre-activations, the target rows caught up first.

        Args:
            x: (index, value) [R, M, n] of a minibatch's states (the first ``num_now`` items)
                then its next states.
            num_now (int): N, the minibatch's states.
            bias (Tensor [R, H]): the online bias.
            bias_target (Tensor [R, H]): the target network's bias.

        Returns:
            (states [R, N, H], next states [2, R, M - N, H]): the states' on the online
            weights, the next states' on the online ([0]) and target ([1]) weights; the same
            as :meth:`catch_up` of the next states' index then
            :meth:`~neorl_torch.baselines.dqn.LeanQ.first_layer` three times, in one pass.
        """
        index, value = x
        R, M, _ = index.shape
        H = self.weight.shape[2]
        out = torch.empty(R, num_now, H)
        out_next = torch.empty(2, R, M - num_now, H)
        weight, _, _, target = self._views
        both = out_next.numpy()
        learn_forward(index.numpy(), value.numpy(), num_now, self.num_features, weight, target,
                      self._synced, self.step, self.tau or 0.0, bias.detach().numpy(),
                      bias_target.detach().numpy(), out.numpy(), both[0], both[1])
        return out, out_next

    def rows_forward(self, x: tuple[torch.Tensor, torch.Tensor], bias: torch.Tensor
                     ) -> torch.Tensor:
        """The online first layer's pre-activations [R, N, H] of (index, value) [R, N, n]."""
        index, value = x
        out = torch.empty(*index.shape[:2], self.weight.shape[2])
        rows_forward(index.numpy(), value.numpy(), self._views[0], self.num_features,
                     bias.detach().numpy(), out.numpy())
        return out

    def apply(self, grad: torch.Tensor, marked: np.ndarray) -> None:
        """One gradient step of the rows ``marked`` [R, D] flags, whose gradient ``grad`` holds.

        ``grad`` [R, D, H] is zero outside those rows and is zeroed in them, and ``marked`` is
        cleared (the buffers :meth:`~neorl_torch.baselines.dqn.LeanQ.first_layer_backward`
        fills; the lean loop uses :meth:`backward_apply`, which does both in one pass).
        """
        self.step += 1
        beta1, beta2 = BETAS
        step_size = self.lr * math.sqrt(1 - beta2**self.step) / (1 - beta1**self.step)
        weight, exp_avg, exp_avg_sq, target = self._views
        lazy_adam_rows(weight, grad.numpy().reshape(weight.shape), exp_avg,
                       exp_avg_sq, marked.reshape(-1), target, self._synced, self.step,
                       step_size, beta1, beta2, EPS, self.tau or 0.0)

    def backward_apply(self, x: tuple[torch.Tensor, torch.Tensor], grad: torch.Tensor) -> None:
        """The gradient of the weight from that of the layer's outputs [R, N, H], and a step.

        The same as :meth:`~neorl_torch.baselines.dqn.LeanQ.first_layer_backward` then
        :meth:`apply`, run by run, without a gradient buffer of the whole layer.
        """
        if not hasattr(self, "_scratch"):
            self._scratch = np.zeros(self.weight.shape[1:], dtype=np.float32)
            self._marked = np.zeros(self.weight.shape[1], dtype=bool)
        self.step += 1
        beta1, beta2 = BETAS
        step_size = self.lr * math.sqrt(1 - beta2**self.step) / (1 - beta1**self.step)
        index, value = (t.contiguous() for t in x)
        weight, exp_avg, exp_avg_sq, target = self._views
        backward_lazy_adam(index.numpy(), value.numpy(), grad.contiguous().numpy(),
                           self._scratch, self._marked, weight, exp_avg, exp_avg_sq, target,
                           self._synced, self.step, step_size, beta1, beta2, EPS,
                           self.tau or 0.0)

    def sync(self) -> None:
        """Bring every target row up to date (before the target is saved or read whole)."""
        if self.tau is None:
            return
        weight, _, _, target = self._views
        catch_up_all(weight, target, self._synced, self.step, self.tau)

    def hard_update(self) -> None:
        """Hard target update: the target weights become the online ones."""
        self.target.copy_(self.weight.detach())
        self._synced[:] = self.step

    def state_dict(self) -> dict[str, Any]:
        """Lazy Adam's state as SparseAdam names it (``step``, ``exp_avg``, ``exp_avg_sq``)."""
        return {"step": torch.tensor(float(self.step)), "exp_avg": self.exp_avg,
                "exp_avg_sq": self.exp_avg_sq}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; the target weights must be synced (as saved)."""
        self.step = int(state["step"])
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])
        self._synced[:] = self.step


def sparse_adam_rows(weight: torch.Tensor, grad: torch.Tensor, exp_avg: torch.Tensor,
                     exp_avg_sq: torch.Tensor, rows: torch.Tensor, step: int, lr: float) -> None:
    """``torch.optim.SparseAdam``'s update of the rows ``rows`` of 2-D ``weight``, in torch.

    Args:
        weight (Tensor [M, H]): the weights, updated in place.
        grad (Tensor [M, H]): their gradient.
        exp_avg (Tensor [M, H]): Adam's first moments, updated in place.
        exp_avg_sq (Tensor [M, H]): Adam's second moments, updated in place.
        rows (LongTensor [k]): distinct rows the step's minibatch read.
        step (int): this gradient step, counted from 1.
        lr (float): learning rate.
    """
    beta1, beta2 = BETAS
    g = grad.index_select(0, rows)
    m = exp_avg.index_select(0, rows).lerp_(g, 1 - beta1)
    v = exp_avg_sq.index_select(0, rows).lerp_(g * g, 1 - beta2)
    exp_avg.index_copy_(0, rows, m)
    exp_avg_sq.index_copy_(0, rows, v)
    step_size = lr * math.sqrt(1 - beta2**step) / (1 - beta1**step)
    weight.index_add_(0, rows, m.div_(v.sqrt_().add_(EPS)), alpha=-step_size)
