"""The DQN baseline's lazy first layer: lazy Adam is SparseAdam, lazy soft updates eager ones."""


import numpy as np
import pytest
import torch

from neorl_torch.baselines.dqn import run, validate_dqn
from neorl_torch.baselines.dqn_lazy import catch_up_all, sparse_adam_rows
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


def test_sparse_adam_rows_is_sparse_adam_and_unread_rows_stay_put():
    # The torchrl loop's lazy Adam in torch (and the compiled step's reference in
    # test_dqn_step) against torch.optim.SparseAdam on the same sparse gradients.
    w0 = torch.randn(R, D, H, generator=torch.Generator().manual_seed(0))
    reference = torch.nn.Parameter(w0.clone().view(R * D, H))
    optimizer = torch.optim.SparseAdam([reference], lr=0.01)
    in_torch = w0.clone().view(R * D, H)
    moments = torch.zeros(R * D, H), torch.zeros(R * D, H)
    for step, (rows, grad) in enumerate(_steps(1), start=1):
        reference.grad = torch.sparse_coo_tensor(rows.unsqueeze(0), grad, (R * D, H),
                                                 check_invariants=True)
        optimizer.step()
        dense_grad = torch.zeros(R * D, H).index_copy_(0, rows, grad)
        sparse_adam_rows(in_torch, dense_grad, *moments, rows, step, lr=0.01)
        torch.testing.assert_close(in_torch, reference.detach(), rtol=0, atol=1e-6)
    state = optimizer.state[reference]
    torch.testing.assert_close(moments[0], state["exp_avg"], rtol=0, atol=1e-7)
    torch.testing.assert_close(moments[1], state["exp_avg_sq"], rtol=0, atol=1e-7)
    # Never read: weights exactly as they were, moments zero. Read with a zero gradient: moved.
    assert torch.equal(in_torch[:2], w0.view(R * D, H)[:2])
    assert not moments[0][:2].any()
    assert not torch.equal(in_torch, w0.view(R * D, H))


def test_lazy_target_catch_up_equals_the_eager_polyak_update():
    # The closed-form catch-up of target rows whose online rows stood still (catch_up_all)
    # against tau-soft updates made one step at a time.
    tau, steps = 0.05, 30
    g = torch.Generator().manual_seed(2)
    weight = torch.randn(R * D, H, generator=g)
    target = weight + 0.3 * torch.randn(R * D, H, generator=g)
    synced = np.where(np.arange(R * D) % 2 == 0, steps - 7, 0)  # up to date at these steps
    synced[-1] = steps  # and one row up to date already
    eager = target.clone()
    for step in range(steps):  # the soft update of step `step`, for the rows it applies to
        behind = torch.from_numpy(synced <= step)
        eager[behind] = torch.lerp(eager[behind], weight[behind], tau)
    catch_up_all(weight.numpy(), target.numpy(), synced, steps, tau)
    assert (synced == steps).all()
    torch.testing.assert_close(target, eager, rtol=0, atol=1e-6)
    assert not torch.allclose(target[0], target[1], atol=1e-3)  # different gaps, different rows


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
