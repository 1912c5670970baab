"""The DQN lean loop's compiled gradient step against torch: autograd, Adam, SparseAdam, lerp."""

import numpy as np
import pytest
import torch

from neorl_torch.baselines import _lean_arm_kernels as kernels
from neorl_torch.baselines.dqn import LeanQ, QNetwork
from neorl_torch.baselines.dqn_lazy import sparse_adam_rows
from neorl_torch.baselines.dqn_step import FusedLearner
from neorl_torch.envs import WaterWorldConfig, WaterWorldEngine

WORLD = WaterWorldConfig()
R, N, HIDDEN, LR, GAMMA = 3, 8, 16, 5e-4, 0.95


def _frames(steps=80, seed=0):
    """Observations [steps, R, D] of R worlds under random actions (a stand-in replay)."""
    engine = WaterWorldEngine(WORLD, R, seed=seed)
    engine.reset()
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(steps):
        engine.step(rng.integers(0, 4, R))
        frames.append(engine.observation())
    return torch.from_numpy(np.stack(frames))


def _inputs(net, obs):
    """The lean loop's network input of observations [R, M, D]: (index, value) or vectors."""
    qin = net.input
    if qin.observation == "vector":
        return obs * qin.scale
    flat = obs.reshape(-1, obs.shape[-1]).numpy()
    n = qin.nres.num_active
    index, value = np.empty((flat.shape[0], n), np.int64), np.empty((flat.shape[0], n), np.float32)
    kernels.nres_sparse(flat, *qin.nres.kernel_tables(), index, value)
    shape = (*obs.shape[:2], n)
    return torch.from_numpy(index).view(shape), torch.from_numpy(value).view(shape)


def _minibatches(net, steps, seed):
    """Per gradient step: inputs of [R, 2N] samples (states, then next states), actions and
    rewards [R, N]."""
    frames = _frames(seed=seed)
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(steps):
        pick = torch.randint(0, frames.shape[0], (2 * N,), generator=g)
        out.append((_inputs(net, frames[pick].transpose(0, 1).contiguous()),
                    torch.randint(0, 4, (R, N), generator=g),
                    torch.randn(R, N, generator=g)))
    return out


def _stack(batches, sparse):
    """K minibatches as the stacked [K, ...] arguments of FusedLearner.learn."""
    inputs = [b[0] for b in batches]
    x = tuple(torch.stack(t) for t in zip(*inputs, strict=True)) if sparse else torch.stack(inputs)
    return x, torch.stack([b[1] for b in batches]), torch.stack([b[2] for b in batches])


class _Reference:
    """One DQN gradient step in torch: autograd, Adam (SparseAdam rows for a lazy first
    weight) and eager target updates of every tensor."""

    def __init__(self, lean, online, target, lazy, tau, hard_every):
        self.lean, self.lazy, self.tau, self.hard_every = lean, lazy, tau, hard_every
        self.online = [torch.nn.Parameter(p.clone()) for p in online]
        self.target = [t.clone() for t in target]
        self.sparse = lean.first is not None
        dense = self.online[1:] if lazy else self.online
        self.optimizer = torch.optim.Adam(dense, lr=LR, foreach=False)
        self.first_moments = torch.zeros_like(online[0]), torch.zeros_like(online[0])
        self.step = 0

    def learn(self, inputs, actions, rewards):
        if self.sparse:
            now = tuple(t[:, :N] for t in inputs)
            nxt = tuple(t[:, N:] for t in inputs)
        else:
            now, nxt = inputs[:, :N], inputs[:, N:]
        for p in self.online:
            p.grad = None
        q = self.lean.forward(self.online, now)
        predicted = q.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            best = self.lean.forward(self.online, nxt).argmax(-1, keepdim=True)
            y = rewards + GAMMA * self.lean.forward(self.target, nxt).gather(-1, best).squeeze(-1)
        loss = torch.nn.functional.smooth_l1_loss(predicted, y, reduction="none")
        loss.mean(1).sum().backward()
        self.optimizer.step()
        self.step += 1
        with torch.no_grad():
            if self.lazy:
                weight = self.online[0]
                D, H = weight.shape[1:]
                rows = (now[0] + torch.arange(R).view(R, 1, 1) * D).unique()
                sparse_adam_rows(weight.data.view(R * D, H), weight.grad.view(R * D, H),
                                 *(m.view(R * D, H) for m in self.first_moments), rows,
                                 self.step, LR)
            for t, p in zip(self.target, self.online, strict=True):
                if self.tau > 0:
                    t.lerp_(p, self.tau)
                elif self.step % self.hard_every == 0:
                    t.copy_(p)
        return loss.detach().sum(1), (predicted - y).abs().sum(1)


def _pair(observation, first_layer, tau, hard_every, seed=1, dueling=False, share_ovc=False):
    net = QNetwork(observation, HIDDEN, 2, WORLD, list(range(R)), seed=seed, dueling=dueling,
                   share_ovc=share_ovc)
    lean = LeanQ(net)
    online = [p.detach().clone() for p in lean.parameters()]
    g = torch.Generator().manual_seed(seed)
    target = [p + 0.05 * torch.randn(p.shape, generator=g) for p in online]  # behind online
    lazy = observation == "nres" and first_layer == "lazy"
    reference = _Reference(lean, online, target, lazy, tau, hard_every)
    fused = FusedLearner(online, target, observation == "nres", lazy, N, LR, tau, hard_every,
                         GAMMA, True, dueling)
    return net, reference, fused


CASES = [("nres", "lazy", 0.1, 0), ("nres", "lazy", 0.0, 2), ("nres", "exact", 0.1, 0),
         ("vector", "lazy", 0.1, 0), ("vector", "lazy", 0.0, 3)]
#: The same with the options the lean loop takes: a dueling head, a shared OVC block.
OPTION_CASES = [("nres", "lazy", 0.1, 0, {"dueling": True}),
                ("vector", "lazy", 0.0, 3, {"dueling": True}),
                ("nres", "lazy", 0.1, 0, {"share_ovc": True}),
                ("nres", "exact", 0.1, 0, {"share_ovc": True, "dueling": True})]


@pytest.mark.parametrize(("observation", "first_layer", "tau", "hard_every", "options"),
                         [(*case, {}) for case in CASES] + OPTION_CASES)
def test_learn_steps_equal_autograd_adam_and_eager_target_updates(observation, first_layer,
                                                                  tau, hard_every, options):
    net, reference, fused = _pair(observation, first_layer, tau, hard_every, **options)
    sparse = observation == "nres"
    batches = _minibatches(net, 5, seed=2)
    for group in (batches[:2], batches[2:]):  # K = 2 then K = 3 steps a call
        sums = fused.learn(*_stack(group, sparse))
        for k, batch in enumerate(group):
            loss, error = reference.learn(*batch)
            torch.testing.assert_close(torch.from_numpy(sums[k, :, 0]).float(), loss,
                                       rtol=1e-4, atol=1e-5)
            torch.testing.assert_close(torch.from_numpy(sums[k, :, 1]).float(), error,
                                       rtol=1e-4, atol=1e-5)
    fused.sync()  # the lazy target rows brought up to date
    assert fused.step == reference.step == 5
    moments = [(p, reference.optimizer.state[p]) for p in reference.optimizer.param_groups[0][
        "params"]]
    for got, want in zip(fused.online, reference.online, strict=True):
        # Adam's first steps are about lr * sign(gradient): a gradient that rounds to the other
        # sign in one of them moves a weight by up to 2 lr; all but a few agree to float32.
        difference = (got - want.detach()).abs()
        assert difference.max() <= 2 * LR * reference.step
        assert (difference > 1e-5).float().mean() <= 0.002
    for got, want in zip(fused.target, reference.target, strict=True):
        difference = (got - want).abs()
        assert (difference > 1e-5).float().mean() <= 0.002
    by_param = {id(p): state for p, state in moments}
    for (m, v), p in zip(fused.moments, reference.online, strict=True):
        if id(p) in by_param:
            want_m, want_v = by_param[id(p)]["exp_avg"], by_param[id(p)]["exp_avg_sq"]
        else:  # the lazy first weight's moments
            want_m, want_v = reference.first_moments
        torch.testing.assert_close(m, want_m, rtol=1e-3, atol=1e-6)
        torch.testing.assert_close(v, want_v, rtol=1e-3, atol=1e-8)
    if observation == "nres" and first_layer == "lazy":  # rows no state read: untouched
        D = fused.online[0].shape[1]
        read = torch.zeros(R, D, dtype=torch.bool)
        for batch in batches:
            read[torch.arange(R).view(R, 1, 1), batch[0][0][:, :N]] = True
        assert not fused.moments[0][0][~read].any()
        assert (fused.moments[0][0][read] != 0).any(-1).float().mean() > 0.9


@pytest.mark.parametrize(("observation", "first_layer", "tau", "hard_every"), CASES)
def test_k_steps_in_one_call_equal_k_calls_of_one(observation, first_layer, tau, hard_every):
    # Run by run, each run's K steps in a row: the same bits as K steps one after another.
    net, _, together = _pair(observation, first_layer, tau, hard_every, seed=3)
    _, _, apart = _pair(observation, first_layer, tau, hard_every, seed=3)
    sparse = observation == "nres"
    batches = _minibatches(net, 4, seed=4)
    sums = together.learn(*_stack(batches, sparse))
    for k, batch in enumerate(batches):
        one = apart.learn(*_stack([batch], sparse))
        assert np.array_equal(one[0], sums[k])
    for learner in (together, apart):
        learner.sync()
    for a, b in zip(together.online + together.target, apart.online + apart.target,
                    strict=True):
        assert torch.equal(a, b)
    for (m1, v1), (m2, v2) in zip(together.moments, apart.moments, strict=True):
        assert torch.equal(m1, m2) and torch.equal(v1, v2)


def test_saved_optimizer_state_holds_the_moments_and_step():
    net, _, fused = _pair("nres", "lazy", 0.1, 0, seed=5)
    assert not fused.optimizer().state  # before the first step: nothing to resume
    fused.learn(*_stack(_minibatches(net, 2, seed=6), True))
    optimizer = fused.optimizer()
    for p, (m, v) in zip(fused.online, fused.moments, strict=True):
        state = optimizer.state[p]
        assert float(state["step"]) == 2
        assert state["exp_avg"] is m and state["exp_avg_sq"] is v


@pytest.mark.parametrize("params", [{"observation": "nres"},
                                    {"observation": "nres", "target_every": 7},
                                    {"observation": "vector"}])
def test_a_runs_bits_do_not_depend_on_its_chunk(params):
    # Each run's step is its own compiled pass, so a run learns the same bits alone, first or
    # last in its chunk: the study runner may size DQN's chunks as it likes.
    from neorl_torch.baselines.dqn import run
    from neorl_torch.train.chunks import ChunkRequest

    def chunk(run_ids):
        return run(ChunkRequest(arm="DQN", kind="dqn", run_ids=run_ids, seed=9, minutes=0.3,
                                world=WORLD, save_agents=True,
                                params={**params, "hidden": 16, "learning_starts": 200}))

    three, last_two = chunk([0, 1, 2]), chunk([1, 2])
    assert three.rewards[1:].tobytes() == last_two.rewards.tobytes()
    for got, want in zip(three.agents[1:], last_two.agents, strict=True):
        state = want["state"]  # weights, targets, Adam's moments after ~175 gradient steps
        assert sorted(got["state"]) == sorted(state)
        for name, tensor in state.items():
            assert torch.equal(got["state"][name], tensor), name
    first, second = (a["state"] for a in three.agents[:2])
    assert not all(torch.equal(first[k], second[k]) for k in first)  # runs are their own
