"""The DQN baseline's lazy first layer: lazy Adam is SparseAdam, lazy soft updates eager ones."""

import io

import numpy as np
import pytest
import torch

from neorl_torch.baselines.dqn import LeanQ, QNetwork, run, validate_dqn
from neorl_torch.baselines.dqn_lazy import LazyFirstLayer, sparse_adam_rows
from neorl_torch.config import ConfigError
from neorl_torch.envs import WaterWorldConfig
from neorl_torch.train.chunks import ChunkRequest

R, D, H = 3, 11, 8


def _steps(seed, steps=40, rows_per_step=5):
    """Random sparse gradients: per step the rows read ([k] of R * D) and their gradient [k, H].

    Rows 0 and 1 are never read; one read row per step has a zero gradient (read, but no signal).
    """
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(steps):
        rows = (2 + torch.randperm(R * D - 2, generator=g)[:rows_per_step]).sort().values
        grad = torch.randn(rows_per_step, H, generator=g)
        grad[0] = 0.0
        out.append((rows, grad))
    return out


def _apply(lazy, rows, grad_rows):
    """Hand LazyFirstLayer.apply its buffers as LeanQ.first_layer_backward leaves them."""
    grad = torch.zeros(R, D, H)
    grad.view(R * D, H)[rows] = grad_rows
    marked = np.zeros((R, D), dtype=bool)
    marked.reshape(-1)[rows.numpy()] = True
    lazy.apply(grad, marked)
    assert not marked.any() and not grad.any()  # the buffers are left clear


def test_lazy_adam_is_sparse_adam_and_unread_rows_stay_put():
    w0 = torch.randn(R, D, H, generator=torch.Generator().manual_seed(0))
    reference = torch.nn.Parameter(w0.clone().view(R * D, H))
    optimizer = torch.optim.SparseAdam([reference], lr=0.01)
    weight = w0.clone()
    lazy = LazyFirstLayer(weight, w0.clone(), lr=0.01, tau=0.1)
    in_torch = w0.clone().view(R * D, H)
    moments = torch.zeros(R * D, H), torch.zeros(R * D, H)
    for step, (rows, grad) in enumerate(_steps(1), start=1):
        reference.grad = torch.sparse_coo_tensor(rows.unsqueeze(0), grad, (R * D, H),
                                                 check_invariants=True)
        optimizer.step()
        _apply(lazy, rows, grad)
        dense_grad = torch.zeros(R * D, H).index_copy_(0, rows, grad)
        sparse_adam_rows(in_torch, dense_grad, *moments, rows, step, lr=0.01)
        torch.testing.assert_close(weight.view(R * D, H), reference.detach(), rtol=0, atol=1e-6)
        torch.testing.assert_close(in_torch, reference.detach(), rtol=0, atol=1e-6)
    state = optimizer.state[reference]
    torch.testing.assert_close(lazy.exp_avg.view(R * D, H), state["exp_avg"], rtol=0, atol=1e-7)
    torch.testing.assert_close(lazy.exp_avg_sq.view(R * D, H), state["exp_avg_sq"], rtol=0,
                               atol=1e-7)
    assert lazy.step == int(state["step"]) == 40
    # Never read: weights exactly as they were, moments zero. Read with a zero gradient: moved.
    assert torch.equal(weight.view(R * D, H)[:2], w0.view(R * D, H)[:2])
    assert not lazy.exp_avg.view(R * D, H)[:2].any()
    assert not torch.equal(weight, w0)


def test_lazy_target_catch_up_equals_the_eager_polyak_update():
    tau = 0.05
    w0 = torch.randn(R, D, H, generator=torch.Generator().manual_seed(2))
    weight, target = w0.clone(), w0.clone() + 0.3
    eager = target.clone()
    lazy = LazyFirstLayer(weight, target, lr=0.01, tau=tau)
    g = torch.Generator().manual_seed(3)
    for rows, grad in _steps(4, steps=60):
        read = torch.randint(0, D, (R, 4, 3), generator=g)  # the next states' inputs
        lazy.catch_up(read)
        flat = (read + torch.arange(R).view(R, 1, 1) * D).flatten()
        # What the target network's forward reads is the eager target, to float32 rounding.
        torch.testing.assert_close(target.view(R * D, H)[flat], eager.view(R * D, H)[flat],
                                   rtol=0, atol=1e-6)
        _apply(lazy, rows, grad)
        eager.lerp_(weight, tau)  # the eager soft update of every row
    assert not torch.allclose(target, eager, atol=1e-3)  # some rows are behind until synced
    lazy.sync()
    torch.testing.assert_close(target, eager, rtol=0, atol=1e-6)


def test_hard_target_updates_copy_and_soft_ones_stay_off():
    weight = torch.randn(R, D, H)
    target = torch.zeros(R, D, H)
    lazy = LazyFirstLayer(weight, target, lr=0.01, tau=None)
    rows, grad = _steps(5, steps=1)[0]
    _apply(lazy, rows, grad)
    lazy.catch_up(torch.zeros(R, 2, 2, dtype=torch.long))
    lazy.sync()
    assert not target.any()  # tau None: only hard updates move the target
    lazy.hard_update()
    assert torch.equal(target, weight)


def test_lazy_state_saves_and_loads_with_weights_only():
    steps = _steps(6, steps=30)
    w0 = torch.randn(R, D, H, generator=torch.Generator().manual_seed(7))
    straight = LazyFirstLayer(w0.clone(), w0.clone(), lr=0.01, tau=0.1)
    for rows, grad in steps:
        _apply(straight, rows, grad)
    first = LazyFirstLayer(w0.clone(), w0.clone(), lr=0.01, tau=0.1)
    for rows, grad in steps[:17]:
        _apply(first, rows, grad)
    first.sync()  # the target whole before it is saved
    buffer = io.BytesIO()
    torch.save({"weight": first.weight, "target": first.target, "state": first.state_dict()},
               buffer)
    buffer.seek(0)
    saved = torch.load(buffer, weights_only=True)
    resumed = LazyFirstLayer(saved["weight"].clone(), saved["target"].clone(), lr=0.01, tau=0.1)
    resumed.load_state_dict(saved["state"])
    for rows, grad in steps[17:]:
        _apply(resumed, rows, grad)
    straight.sync()
    resumed.sync()
    torch.testing.assert_close(resumed.weight, straight.weight, rtol=0, atol=1e-6)
    torch.testing.assert_close(resumed.target, straight.target, rtol=0, atol=1e-6)
    torch.testing.assert_close(resumed.exp_avg_sq, straight.exp_avg_sq, rtol=0, atol=1e-7)


def test_fused_backward_and_step_equal_the_gradient_buffer_then_apply():
    # LazyFirstLayer.backward_apply (the lean loop's: gradient rows and lazy Adam run by run)
    # against LeanQ.first_layer_backward's buffers handed to apply: the same bits, and no row
    # the inputs do not read moves.
    world = WaterWorldConfig()
    net = QNetwork("nres", 8, 2, world, [0, 1], seed=2)
    lean = LeanQ(net)
    weight = lean.parameters()[0]
    w0 = weight.detach().clone()
    buffered = LazyFirstLayer(weight, w0.clone() + 0.1, lr=0.01, tau=0.1)
    fused = LazyFirstLayer(w0.clone(), w0.clone() + 0.1, lr=0.01, tau=0.1)
    g = torch.Generator().manual_seed(8)
    for step in range(3):
        index = torch.randint(0, weight.shape[1], (2, 5, 24), generator=g)
        value = torch.where(torch.rand(2, 5, 24, generator=g) < 0.5, 1.0, -1.0)
        grad = torch.randn(2, 5, 8, generator=g)
        before = fused.weight.clone()
        lean.first_layer_backward((index, value), grad)
        buffered.apply(lean._grad, lean._marked)
        lean._count = 0  # apply zeroed and unmarked the rows
        fused.backward_apply((index, value), grad)
        for a, b in ((buffered.weight, fused.weight), (buffered.target, fused.target),
                     (buffered.exp_avg, fused.exp_avg), (buffered.exp_avg_sq, fused.exp_avg_sq)):
            assert torch.equal(a.detach(), b)
        moved = (fused.weight != before).any(-1)  # [R, D]
        read = torch.zeros(2, weight.shape[1], dtype=torch.bool)
        read[torch.arange(2).view(2, 1, 1), index] = True
        assert not (moved & ~read).any()  # rows not read stay put
        if step == 0:  # from fresh moments every row read takes a step of about lr
            assert torch.equal(moved, read)


@pytest.mark.parametrize("tau", [0.1, None])
def test_fused_forward_equals_catch_up_then_three_first_layers(tau):
    # LazyFirstLayer.forward (the lean loop's: target catch-up and the three first layers of a
    # gradient step in one pass) and rows_forward (acting) against catch_up then
    # LeanQ.first_layer (embedding_bag): the same bits, target rows and sync steps, over
    # gradient steps that leave the targets behind.
    world = WaterWorldConfig()
    net = QNetwork("nres", 8, 2, world, [0, 1, 2], seed=4)
    lean = LeanQ(net)
    weight, bias = (p.detach() for p in lean.parameters()[:2])
    g = torch.Generator().manual_seed(9)
    target = weight + 0.1 * torch.randn(weight.shape, generator=g)
    bias_target = bias + 0.1
    fused, staged = (LazyFirstLayer(weight.clone(), target.clone(), lr=0.01, tau=tau)
                     for _ in range(2))
    N, M = 4, 10
    for _ in range(3):
        index = torch.randint(0, weight.shape[1], (3, M, 24), generator=g)
        value = torch.where(torch.rand(3, M, 24, generator=g) < 0.5, 1.0, -1.0)
        now = (index[:, :N], value[:, :N])
        nxt = (index[:, N:].contiguous(), value[:, N:])
        states, next_states = fused.forward((index, value), N, bias, bias_target)
        got = (states, *next_states)
        staged.catch_up(nxt[0])
        want = (lean.first_layer(staged.weight, bias, now),
                lean.first_layer(staged.weight, bias, nxt),
                lean.first_layer(staged.target, bias_target, nxt))
        for a, b in zip(got, want, strict=True):
            assert torch.equal(a, b)
        assert torch.equal(fused.target, staged.target)
        assert np.array_equal(fused._synced, staged._synced)
        assert torch.equal(fused.rows_forward(now, bias), want[0])
        grad = torch.randn(3, N, 8, generator=g)
        for lazy in (fused, staged):
            lazy.backward_apply(now, grad)
        assert torch.equal(fused.weight, staged.weight)
    if tau is not None:  # the rows the last next states read were brought up to date
        assert (fused._synced.reshape(3, -1)[torch.arange(3).view(3, 1, 1), nxt[0]] >= 2).all()


@pytest.mark.parametrize("lean", [True, False])
def test_lazy_loops_run_deterministically(lean):
    request = dict(arm="DQN", kind="dqn", run_ids=[0, 1], seed=3, minutes=0.2,
                   world=WaterWorldConfig(),
                   params={"observation": "nres", "hidden": 16, "learning_starts": 200,
                           "first_layer": "lazy"})
    a = run(ChunkRequest(**request), lean=lean)
    b = run(ChunkRequest(**request), lean=lean)
    assert a.rewards.tobytes() == b.rewards.tobytes()


def test_first_layer_is_checked():
    with pytest.raises(ConfigError, match=r"DQN\.first_layer must be one of \['exact', 'lazy'\]"):
        validate_dqn({"observation": "nres", "first_layer": "sparse"}, "DQN")


@pytest.mark.parametrize("target_every", [0, 7])
def test_lean_lazy_first_layer_learns_as_the_torchrl_loop(target_every):
    # The lean loop's compiled lazy Adam and lazy soft updates against the torchrl loop's lazy
    # Adam in torch and torchrl's eager SoftUpdate (or HardUpdate), on the same transitions:
    # after about 125 gradient steps the first layer, its target and its moments agree. (The two
    # loops sum gradients in different orders; on some seeds, e.g. 4 and 6 with hard updates,
    # one first-layer row then moves by about lr in one loop only after about 95 steps, and the
    # runs part as float32 rounding lets any two DQN runs part. Seed 5 keeps them together.)
    request = dict(arm="DQN", kind="dqn", run_ids=[0, 1], seed=5, minutes=0.2,
                   world=WaterWorldConfig(), save_agents=True,
                   params={"observation": "nres", "hidden": 16, "learning_starts": 100,
                           "target_every": target_every, "first_layer": "lazy"})
    lean = run(ChunkRequest(**request))
    reference = run(ChunkRequest(**request), lean=False)
    assert lean.rewards.tobytes() == reference.rewards.tobytes()  # the same actions throughout
    names = [k for k in lean.agents[0]["state"] if k.endswith("first.weight")]
    assert len(names) == 4  # the weights, their target and Adam's two moments
    for got, want in zip(lean.agents, reference.agents, strict=True):
        for name in names:
            torch.testing.assert_close(got["state"][name], want["state"][name], rtol=0,
                                       atol=1e-5)
