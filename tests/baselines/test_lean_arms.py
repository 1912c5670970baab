"""The lean loops of random, chase (WaterWorld and the water maze) and linear Q give the torchrl
loops' results to the bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from numba import njit

from neorl_torch.baselines import _lean_arm_kernels as kernels
from neorl_torch.baselines import linear_q, scripted
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.watermaze import WaterMazeConfig
from neorl_torch.train.chunks import ChunkRequest

RUN = {"random": scripted.run_random, "chase": scripted.run_chase, "linear-q": linear_q.run}


def _request(kind: str, params: dict, runs: int = 3, minutes: float = 0.2,
             **kw) -> ChunkRequest:
    return ChunkRequest(arm=kind, kind=kind, params=params, run_ids=list(range(2, 2 + runs)),
                        seed=5, minutes=minutes, keep_logs=True, **kw)


def _scalars(result):
    """The logged figures per batch, without the timing ones."""
    return [(step, {k: v for k, v in metrics.items() if not k.startswith("time/")})
            for kind, metrics, step in (r for r in result.logs if r[0] == "scalars")]


def _assert_same(lean, env_loop):
    assert lean.rewards.tobytes() == env_loop.rewards.tobytes()
    assert np.array_equal(lean.green, env_loop.green) and np.array_equal(lean.red, env_loop.red)
    assert _scalars(lean) == _scalars(env_loop)


@pytest.mark.parametrize(
    ("kind", "params", "world"),
    [
        ("random", {}, None),
        ("chase", {}, None),
        ("chase", {"avoid": 0.0, "lead": 0.0}, None),
        ("chase", {"speed": 333.3, "gain": 3.7, "lead": 1.9, "avoid": 1.3, "avoid_radius": 90.0},
         WaterWorldConfig(num_creeps=5)),
    ],
    ids=["random", "chase", "chase-plain", "chase-options-5-creeps"],
)
def test_scripted_lean_loop_equals_env_loop(kind, params, world):
    extra = {} if world is None else {"world": world}
    lean = RUN[kind](_request(kind, params, **extra))
    env_loop = RUN[kind](_request(kind, params, **extra), lean=False)
    _assert_same(lean, env_loop)
    assert lean.green.sum() > 0


@pytest.mark.parametrize(
    ("params", "world"),
    [
        ({}, None),
        ({"share_ovc": False, "alpha": 0.8, "gamma": 0.9}, None),
        ({"epsilon": 0.7, "reward_after_minutes": 0.1}, None),
        ({}, WaterWorldConfig(num_creeps=5)),
    ],
    ids=["defaults", "per-slot-blocks", "explore-hidden-reward", "5-creeps"],
)
def test_linear_q_lean_loop_equals_collector_loop(params, world):
    extra = {"save_agents": True, **({} if world is None else {"world": world})}
    lean = linear_q.run(_request("linear-q", params, minutes=0.3, **extra))
    env_loop = linear_q.run(_request("linear-q", params, minutes=0.3, **extra), lean=False)
    _assert_same(lean, env_loop)
    for a, b in zip(lean.agents, env_loop.agents, strict=True):
        assert torch.equal(a["state"]["W"], b["state"]["W"])
        assert torch.equal(a["shared"]["calls"], b["shared"]["calls"])
    assert any(a["state"]["W"].abs().sum() > 0 for a in lean.agents)  # it learned something


@pytest.mark.parametrize(
    ("kind", "params", "world"),
    [
        ("random", {}, WaterMazeConfig(trial_timeout_seconds=1.0)),
        ("chase", {}, WaterMazeConfig()),
        ("chase", {"speed": 250.0, "gain": 2.5}, WaterMazeConfig(platform_position=(61.3, 170.9))),
    ],
    ids=["random-timeouts", "chase", "chase-slow-elsewhere"],
)
def test_scripted_lean_loop_equals_env_loop_on_the_maze(kind, params, world):
    lean = RUN[kind](_request(kind, params, task="watermaze", world=world))
    env_loop = RUN[kind](_request(kind, params, task="watermaze", world=world), lean=False)
    _assert_same(lean, env_loop)
    assert lean.green.sum() > 0 and len(lean.trials) == len(env_loop.trials)
    for a, b in zip(lean.trials, env_loop.trials, strict=True):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    np.testing.assert_array_equal(lean.metrics["escape_latency_s"],
                                  env_loop.metrics["escape_latency_s"])


def test_the_lean_loops_are_the_default(monkeypatch):
    calls = []
    monkeypatch.setattr(scripted, "_run_lean", lambda *a: calls.append("scripted"))
    monkeypatch.setattr(linear_q, "_run_lean", lambda *a: calls.append("linear-q"))
    for kind in RUN:
        RUN[kind](_request(kind, {}, runs=1, minutes=0.01))
    for kind in ("random", "chase"):
        RUN[kind](_request(kind, {}, runs=1, minutes=0.01, task="watermaze",
                           world=WaterMazeConfig()))
    assert calls == ["scripted", "scripted", "linear-q", "scripted", "scripted"]


def test_norm_kernel_is_torch_norm_to_the_bit():
    rng = np.random.default_rng(0)
    x = (rng.standard_normal((20000, 2)) * rng.choice([1e-3, 1.0, 300.0], (20000, 1)))
    x = x.astype(np.float32)
    expected = torch.from_numpy(x).norm(dim=-1).numpy()

    @njit
    def norms(x, out):
        for i in range(x.shape[0]):
            out[i] = kernels._norm2(x[i, 0], x[i, 1])

    out = np.empty(len(x), dtype=np.float32)
    norms(x, out)
    assert out.tobytes() == expected.tobytes()


@pytest.mark.parametrize("n", [3, 16, 24, 36, 100, 300, 5000])
def test_cascade_sum_kernels_are_torch_sums_to_the_bit(n):
    rng = np.random.default_rng(n)
    R, A, F = 4, 4, 50
    W = (rng.standard_normal((R, A, F)) * rng.choice([1e-3, 1.0, 1e3], (R, A, F)))
    W = W.astype(np.float32)
    index = rng.integers(0, F, (R, n))
    value = rng.choice(np.array([1.0, -1.0], dtype=np.float32), (R, n))
    # As LinearQ.q_values: rows [R, n, A], summed over n.
    runs = torch.arange(R).unsqueeze(-1)
    rows = torch.from_numpy(W).transpose(1, 2)[runs, torch.from_numpy(index)]
    expected = (rows * torch.from_numpy(value).unsqueeze(-1)).sum(-2).numpy()
    terms = (rows * torch.from_numpy(value).unsqueeze(-1)).numpy()  # [R, n, A]

    @njit
    def sums(W, index, value, terms, q, plain):
        level = kernels._level_power(index.shape[1])
        scratch = np.empty(index.shape[1], dtype=np.float32)
        for r in range(W.shape[0]):
            for a in range(W.shape[1]):
                q[r, a] = kernels._cascade_sum_q(W, r, a, index[r], value[r], level, scratch)
                plain[r, a] = kernels._cascade_sum(terms[r, :, a].copy(), level)

    q, plain = np.empty((R, A), dtype=np.float32), np.empty((R, A), dtype=np.float32)
    sums(W, index, value, terms, q, plain)
    assert q.tobytes() == expected.tobytes() and plain.tobytes() == expected.tobytes()
