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
  reads, then updated as eagerly), and for all rows at once by :func:`catch_up_all` (before
  the target network is saved or read whole). The target network seen by every forward is
  therefore the eager one, to float32 rounding.

These are the row primitives, on the ``[R * D, H]`` views of the weights, that the lean loop's
gradient step (:func:`~neorl_torch.baselines.dqn_step.learn_steps`) and its acting
(:func:`rows_forward`) are made of; ``sparse_adam_rows`` is the same lazy Adam in torch, on any
device (the torchrl loop's, and the tests' reference).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from neorl_torch.kernel_flags import NO_NAN_INF as _FAST

#: Digest of the package modules these kernels compile in (numba's cache sees only this file):
#: tests/test_kernel_cache.py holds it to their sources, so an edit there recompiles these.
KERNEL_DEPENDENCIES_SHA256 = "395bf1cdd383937c"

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
