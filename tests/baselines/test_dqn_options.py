"""DQN's options beyond the basic loss: n-step returns, prioritized replay, a dueling head, a
shared OVC block. Hand-computed values, both loops, and the lean loop's fallback."""

import warnings

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from neorl_torch import keys
from neorl_torch.baselines import dqn
from neorl_torch.baselines.dqn import Args, DQNLearner, LeanFallbackWarning, LeanQ, QNetwork
from neorl_torch.baselines.dqn_replay import PRIORITY_EPS, RunPriorities
from neorl_torch.config import ConfigError
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.train.chunks import ChunkRequest

WORLD = WaterWorldConfig()
SMALL = {"hidden": 16, "batch_size": 8, "buffer_size": 500, "learning_starts": 50}


def _request(params, run_ids=(0, 1), minutes=0.1, **kw):
    return ChunkRequest(arm="DQN", kind="dqn", params=params, run_ids=list(run_ids), seed=3,
                        minutes=minutes, world=WORLD, **kw)


# ---------------------------------------------------------------------------- n-step returns
def test_n_step_returns_by_hand():
    reward = torch.tensor([[1.0, 0.0, 2.0, 3.0]])
    returns, end, ended = dqn.n_step_returns(reward, 3, 0.5)
    # d0: 1 + 0.5 * 0 + 0.25 * 2; d1: 0 + 0.5 * 2 + 0.25 * 3
    torch.testing.assert_close(returns, torch.tensor([[1.5, 1.75]]))
    assert end.tolist() == [[2, 2]] and not ended.any()
    # Decision 1 ends its trial: d0 keeps its reward and stops there, d1 is its own end.
    returns, end, ended = dqn.n_step_returns(reward, 3, 0.5,
                                             torch.tensor([[False, True, False, False]]))
    torch.testing.assert_close(returns, torch.tensor([[1.0, 0.0]]))
    assert end.tolist() == [[1, 0]] and ended.tolist() == [[True, True]]
    one, _, _ = dqn.n_step_returns(reward, 1, 0.5)
    assert torch.equal(one, reward)


def _steps(first, T=10, D=19):
    """A batch [1, T] of game steps whose observation is its step number (all D columns) and
    whose reward is step number + 1."""
    t = torch.arange(first, first + T, dtype=torch.float32)
    return TensorDict({
        keys.OBSERVATION: t.view(1, T, 1).expand(1, T, D).clone(),
        keys.ACTION: torch.zeros(1, T, dtype=torch.long),
        keys.NEXT: {keys.OBSERVATION: (t + 1).view(1, T, 1).expand(1, T, D).clone(),
                    keys.REWARD: (t + 1).view(1, T, 1),
                    keys.DONE: torch.zeros(1, T, 1, dtype=torch.bool),
                    keys.TERMINATED: torch.zeros(1, T, 1, dtype=torch.bool)},
    }, batch_size=[1, T])


def test_n_step_transitions_discount_the_held_steps_and_cross_batches():
    # action_repeat 2, n_step 2, gamma 0.5: a transition spans 4 game steps,
    # r0 + .5 r1 + .25 r2 + .125 r3, and bootstraps with 0.5^4 from the state 4 steps on.
    args = Args(observation="vector", hidden=8, action_repeat=2, n_step=2, gamma=0.5,
                learning_starts=10**6)
    actor = dqn.make_q_network(args, WORLD, [0], seed=0)
    learner = DQNLearner(args, actor, 100, 3, False, torch.device("cpu"), 50, [0])
    assert learner.loss_module.value_estimator.gamma == pytest.approx(0.5**4)
    learner.learn(_steps(0), 0)
    items = learner._replay_items()
    # rewards 1..10: 1 + 1 + .75 + .5, 3 + 2 + 1.25 + .75, 5 + 3 + 1.75 + 1, 7 + 4 + 2.25 + 1.25
    np.testing.assert_allclose(items["replay.reward"][0], [3.25, 7.0, 10.75, 14.5])
    np.testing.assert_array_equal(items["replay.state"][0, :, 0], [0, 2, 4, 6])
    np.testing.assert_array_equal(items["replay.next_state"][0, :, 0], [4, 6, 8, 10])
    learner.learn(_steps(10), 10)  # decision 4 (steps 8, 9) completes with decision 5
    items = learner._replay_items()
    assert items["replay.reward"].shape == (1, 9)
    assert items["replay.reward"][0, 4] == pytest.approx(9 + 5 + 0.25 * 11 + 0.125 * 12)
    assert items["replay.state"][0, 4, 0] == 8 and items["replay.next_state"][0, 4, 0] == 12


def test_lean_loop_stores_the_torchrl_loops_n_step_transitions():
    # Exploring only (epsilon 1, no gradient step): both loops act alike, so their replays hold
    # the same transitions, bit for bit, and the same n-step decisions wait at the end.
    params = {**SMALL, "observation": "nres", "share_ovc": True, "n_step": 3, "action_repeat": 2,
              "epsilon_start": 1.0, "epsilon_end": 1.0, "learning_starts": 10**6}
    lean = dqn.run(_request(params, save_agents=True, save_replay=True))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the lean loop takes these options: no fallback
        reference_request = _request(params, save_agents=True, save_replay=True)
        lean_again = dqn.run(reference_request)
    assert lean_again.rewards.tobytes() == lean.rewards.tobytes()
    reference = dqn.run(_request(params, save_agents=True, save_replay=True), lean=False)
    assert lean.rewards.tobytes() == reference.rewards.tobytes()
    for got, want in zip(lean.agents, reference.agents, strict=True):
        names = [k for k in want["state"] if k.startswith(("replay.", "pending."))]
        assert "pending.reward" in names and "replay.reward" in names
        for name in names:
            assert torch.equal(got["state"][name], want["state"][name]), name
        assert got["state"]["pending.action"].shape == (2,)  # n_step - 1 decisions wait


# ---------------------------------------------------------------------------- dueling head
def test_dueling_head_is_value_plus_advantage_minus_its_mean():
    net = QNetwork("vector", 8, 2, WORLD, [0, 1], seed=0, dueling=True)
    last = net.mlp.params[max(net.mlp.params.keys(), key=int)]
    with torch.no_grad():
        last["weight"].zero_()
        last["bias"].copy_(torch.tensor([[1.0, 2.0, 4.0, 6.0, 8.0],  # V = 1, A = 2 4 6 8
                                         [0.0, 1.0, 1.0, 1.0, 5.0]]))
    obs = torch.randn(3, 2, WORLD.observation_size)
    # run 0: 1 + A - 5; run 1: 0 + A - 2
    want = torch.tensor([[-2.0, 0.0, 2.0, 4.0], [-1.0, -1.0, -1.0, 3.0]]).expand(3, 2, 4)
    torch.testing.assert_close(net(obs), want)
    lean = LeanQ(net)
    torch.testing.assert_close(lean.forward(lean.parameters(), obs.transpose(0, 1) * net.input
                                            .scale), want.transpose(0, 1))


# ---------------------------------------------------------------------------- prioritized
def test_prioritized_probabilities_and_weights_by_hand():
    per = RunPriorities(6, seed=3, run_ids=[0, 1], alpha=0.5)
    per.added(torch.arange(4))  # four items, max priority 1: p^alpha = 1 each
    assert per.weighted[:4].eq(1).all() and per.weighted[4:].eq(0).all()
    # Run 0 sees |TD errors| 1, 4, 9, 16 (p^0.5 = 1, 2, 3, 4: P = .1 .2 .3 .4); run 1 keeps 1s.
    td = torch.tensor([[1.0, 1.0], [4.0, 1.0], [9.0, 1.0], [16.0, 1.0]]) - PRIORITY_EPS
    per.update(torch.tensor([[0, 0], [1, 1], [2, 2], [3, 3]]), td)
    assert per.max_priority.tolist() == pytest.approx([16.0, 1.0])
    index, probability, weight = per.sample(4, 4000, call=0, beta=0.5)
    assert index.shape == (4000, 2) and index.max() <= 3
    p0 = torch.tensor([0.1, 0.2, 0.3, 0.4], dtype=torch.float64)
    torch.testing.assert_close(probability[:, 0], p0[index[:, 0]])
    torch.testing.assert_close(probability[:, 1], torch.full((4000,), 0.25, dtype=torch.float64))
    # w = (P_min / P)^beta: 1, (1/2)^.5, (1/3)^.5, (1/4)^.5; uniform run: 1
    w0 = torch.tensor([1.0, 0.5**0.5, (1 / 3) ** 0.5, 0.5])
    torch.testing.assert_close(weight[:, 0], w0[index[:, 0]])
    assert weight[:, 1].eq(1).all()
    share = torch.bincount(index[:, 0], minlength=4).double() / 4000
    torch.testing.assert_close(share, p0, atol=0.03, rtol=0)
    # A new item gets the run's largest priority yet: 16^0.5 = 4 on run 0, 1 on run 1.
    per.added(torch.tensor([4]))
    torch.testing.assert_close(per.weighted[4], torch.tensor([4.0, 1.0], dtype=torch.float64))
    # A run's draws are its own: the same with another run beside it, and another call differs.
    alone = RunPriorities(6, seed=3, run_ids=[1], alpha=0.5)
    alone.added(torch.arange(4))
    assert torch.equal(alone.sample(4, 50, 7, 0.5)[0][:, 0], per.sample(4, 50, 7, 0.5)[0][:, 1])
    assert not torch.equal(per.sample(4, 50, 7, 0.5)[0], per.sample(4, 50, 8, 0.5)[0])


def test_prioritized_chunk_logs_its_replay_figures_and_says_it_leaves_the_lean_loop(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    params = {**SMALL, "observation": "nres", "prioritized": True, "n_step": 2}
    with pytest.warns(LeanFallbackWarning, match="no prioritized; this chunk runs the torchrl"):
        result = dqn.run(_request(params, tb_dir=tmp_path))
    ea = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0})
    ea.Reload()
    tags = ea.Tags()["scalars"]
    for tag in ("losses/td_loss", "losses/q_values", "charts/epsilon", "per/mean_is_weight",
                "per/max_priority"):
        assert any(t.endswith(tag.split("/", 1)[1]) for t in tags), (tag, tags)
    weights = [e.value for t in tags if t.endswith("mean_is_weight") for e in ea.Scalars(t)]
    assert weights and all(0 < w <= 1 for w in weights) and min(weights) < 1
    assert result.rewards.shape == (2, 30)


# ---------------------------------------------------------------------------- both loops
@pytest.mark.parametrize("params", [
    {"observation": "nres", "share_ovc": True, "n_step": 3, "dueling": True},
    {"observation": "vector", "n_step": 2, "dueling": True},
])
def test_lean_and_torchrl_loops_learn_alike_with_the_options(params):
    request = dict(params={**params, "hidden": 16, "learning_starts": 200}, minutes=0.3)
    lean = dqn.run(_request(**request))
    reference = dqn.run(_request(**request), lean=False)
    difference = np.abs(lean.rewards - reference.rewards).sum()
    assert difference <= 0.2 * np.abs(reference.rewards).sum() + 4


@pytest.mark.parametrize(("params", "lean"), [
    ({"observation": "nres", "share_ovc": True, "n_step": 3, "dueling": True}, True),
    ({"observation": "vector", "prioritized": True, "n_step": 2, "dueling": True}, False),
])
def test_a_run_is_the_same_in_any_chunk_with_the_options(params, lean):
    def chunk(run_ids):
        return dqn.run(_request({**SMALL, **params}, run_ids=run_ids), lean=lean)

    both, alone = chunk([0, 1]), chunk([1])
    assert np.abs(both.rewards[1]).sum() > 0
    np.testing.assert_array_equal(both.rewards[1], alone.rewards[0])


@pytest.mark.parametrize(("params", "message"), [
    ({"n_step": 0}, "arm DQN.params.n_step must be an integer >= 1, got 0"),
    ({"share_ovc": "yes"}, "arm DQN.params.share_ovc must be true or false"),
    ({"per_beta": 1.5}, "arm DQN.params.per_beta must be a number in [0, 1], got 1.5"),
    ({"per_alpha": -1}, "arm DQN.params.per_alpha must be a number >= 0, got -1"),
])
def test_bad_options_are_refused_naming_them(params, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        dqn.validate_dqn(params, "arm DQN.params")


def test_the_dqn_tuning_grid_has_the_issues_budget():
    # issue 21: at least 24 settings x 8 runs x 15 game minutes per grid, on tuning seed 1
    from collections import Counter
    from pathlib import Path

    from neorl_torch.studies.spec import load_study

    study = load_study(Path(__file__).parents[2] / "configs" / "tuning-dqn.yaml")
    grids = Counter(a.grid_of for a in study.arms)
    assert set(grids) == {"DQN NRES options", "DQN NRES", "DQN vector"}
    assert min(grids.values()) >= 24
    assert study.runs == 8 and study.minutes == 15 and study.seed == 1
    options = {tuple(sorted(a.grid_point.items())) for a in study.arms
               if a.grid_of == "DQN NRES options"}
    assert (("dueling", True), ("n_step", 3), ("prioritized", True), ("share_ovc", True)) \
        in options


@pytest.mark.parametrize("observation", ["nres", "vector"])
def test_linear_skip_adds_a_linear_map_of_the_input(observation):
    net = QNetwork(observation, 8, 2, WORLD, [0, 1], seed=0, linear_skip=True)
    obs = torch.rand(3, 2, WORLD.observation_size) * WORLD.world_size  # positions in the world
    plain = QNetwork(observation, 8, 2, WORLD, [0, 1], seed=0)
    torch.testing.assert_close(net(obs), plain(obs))  # zero at the start: the plain network
    with torch.no_grad():
        net.skip.weight.normal_()
        net.skip.bias.copy_(torch.tensor([[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, -1.0]]))
    x = net.input.dense(obs)  # [3, 2, D]
    linear = torch.einsum("nrd,rda->nra", x, net.skip.weight) + net.skip.bias
    torch.testing.assert_close(net(obs), plain(obs) + linear, rtol=1e-5, atol=1e-5)


def test_linear_skip_runs_in_the_torchrl_loop_and_says_so():
    params = {**SMALL, "observation": "nres", "share_ovc": True, "linear_skip": True}
    with pytest.warns(LeanFallbackWarning, match="no linear_skip"):
        result = dqn.run(_request(params, save_agents=True))
    state = result.agents[0]["state"]
    skip = [k for k in state if k.endswith("skip.weight") and k.startswith("module.")]
    assert skip and state[skip[0]].abs().sum() > 0  # it learned


# ---------------------------------------------------------------------------- global state
@pytest.mark.parametrize("implementation", ["compiled", "reference"])
def test_a_dqn_chunks_bits_do_not_depend_on_torchs_global_generator(implementation):
    # Every draw of a run comes from its own streams (seed, run id): the chunk does not seed the
    # global generator, and gives the same bits whatever state it finds it in. (Building a
    # torch layer draws its default initial weights from it; the networks then draw their own.)
    params = {"observation": "nres", **SMALL}
    results = []
    for global_seed in (0, 12345):
        torch.manual_seed(global_seed)
        results.append(dqn.run(_request(params), implementation=implementation))
    np.testing.assert_array_equal(results[0].rewards, results[1].rewards)
    assert np.abs(results[0].rewards).sum() > 0  # something was caught: the test can fail
