"""The PPO baseline: its checks, GAE, per-run independence, saving and loading."""

import dataclasses

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential

from neorl_torch.baselines.dqn import ActionRepeat
from neorl_torch.baselines.ppo import (
    Args,
    CategoricalDraw,
    PPOLearner,
    make_gae,
    make_networks,
    run,
    validate_ppo,
)
from neorl_torch.baselines.ppo_saved import ppo_payloads
from neorl_torch.baselines.runs_first import RunsFirst, clip_grad_norm_per_run
from neorl_torch.cli import main
from neorl_torch.config import ConfigError
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.playback import load_agent
from neorl_torch.train.agent_file import write_agent_file
from neorl_torch.train.chunks import ChunkRequest

WORLD = WaterWorldConfig()
#: Small settings: a 0.1-minute chunk (300 game steps) makes 3 updates of 2 x 2 gradient steps.
SMALL = {"hidden": 16, "rollout_steps": 100, "minibatches": 2, "epochs": 2}


@pytest.mark.parametrize(("params", "message"), [
    ({"lr": -1}, "arm P.params.lr must be a number > 0, got -1"),
    ({"gamma": 1.0}, "arm P.params.gamma must be a number in [0, 1), got 1.0"),
    ({"bogus": 1}, "unknown key arm P.params.bogus"),
    ({"action_repeat": 3}, "arm P.params.action_repeat must be one of [1, 2, 5, 10]"),
    ({"rollout_steps": 105}, "arm P.params.rollout_steps must be a multiple of the 10"),
    ({"minibatches": 3}, "arm P.params.minibatches must divide the rollout's 128 decisions"),
    ({"rollout_steps": 20, "minibatches": 4}, "into minibatches of at least 2, got 4"),
    ({"epochs": 0}, "arm P.params.epochs must be an integer >= 1, got 0"),
    ({"share_ovc": "yes"}, "arm P.params.share_ovc must be true or false, got 'yes'"),
    ({"observation": "pixels"}, "needs task 'watermaze'"),
    ({"observation": "rgb"}, "arm P.params.observation must be one of"),
])
def test_bad_params_are_refused_naming_key_and_value(params, message):
    with pytest.raises(ConfigError) as error:
        validate_ppo(params, "arm P.params")
    assert message in str(error.value)


def test_a_maze_arm_needs_pixels():
    validate_ppo({"observation": "pixels"}, "arm P.params", "watermaze")
    with pytest.raises(ConfigError, match=r"on task 'watermaze' use params\.observation='pixels'"):
        validate_ppo({"observation": "nres"}, "arm P.params", "watermaze")


def test_gae_of_a_continuing_rollout_bootstraps_from_the_last_next_state():
    # Value = the observation itself; 3 decisions of 2 runs, nothing done.
    value = TensorDictModule(lambda obs: obs, in_keys=["observation"], out_keys=["state_value"])
    v = torch.tensor([[1.0, 0.0], [2.0, 1.0], [3.0, -1.0], [4.0, 2.0]])  # [L + 1, R]
    r = torch.tensor([[0.5, 1.0], [-1.0, 0.0], [2.0, 1.0]])
    false = torch.zeros(3, 2, 1, dtype=torch.bool)
    td = TensorDict({"observation": v[:-1, :, None],
                     "next": {"observation": v[1:, :, None], "reward": r[:, :, None],
                              "done": false, "terminated": false}}, batch_size=[3, 2])
    make_gae(0.9, 0.5, value)(td)
    # run 0 by hand: deltas 0.5 + 0.9 * 2 - 1 = 1.3, -1 + 0.9 * 3 - 2 = -0.3,
    # 2 + 0.9 * 4 - 3 = 2.6 (bootstrapped from V = 4 after the rollout); A_2 = 2.6,
    # A_1 = -0.3 + 0.45 * 2.6 = 0.87, A_0 = 1.3 + 0.45 * 0.87 = 1.6915.
    # run 1: deltas 1 + 0.9 - 0 = 1.9, 0 - 0.9 - 1 = -1.9, 1 + 1.8 + 1 = 3.8;
    # A_2 = 3.8, A_1 = -1.9 + 0.45 * 3.8 = -0.19, A_0 = 1.9 + 0.45 * -0.19 = 1.8145.
    expected = torch.tensor([[1.6915, 1.8145], [0.87, -0.19], [2.6, 3.8]])
    torch.testing.assert_close(td["advantage"].squeeze(-1), expected)
    torch.testing.assert_close(td["value_target"].squeeze(-1), expected + v[:-1])


@pytest.mark.parametrize("observation", ["vector", "nres", "pixels"])
def test_a_run_is_the_same_bits_alone_and_in_a_chunk(observation):
    from neorl_torch.envs.tasks import world_config

    params = {**SMALL, "observation": observation, "share_ovc": observation == "nres"}
    task = "watermaze" if observation == "pixels" else "waterworld"
    if task == "watermaze":
        params = {**SMALL, "observation": observation, "conv_channels": 4, "conv_hidden": 16}

    def chunk(run_ids):
        return run(ChunkRequest(arm="PPO", kind="ppo", params=params, run_ids=run_ids, seed=3,
                                minutes=0.1, save_agents=True, task=task,
                                world=world_config(task)))

    three, alone = chunk([0, 1, 2]), chunk([1])
    np.testing.assert_array_equal(three.rewards[1], alone.rewards[0])
    assert not np.array_equal(three.rewards[0], three.rewards[1])  # the runs differ
    inside, solo = three.agents[1]["state"], alone.agents[0]["state"]
    assert sorted(inside) == sorted(solo)
    for name, tensor in solo.items():  # weights and Adam's moments after 12 gradient steps
        assert torch.equal(inside[name], tensor), name
    assert int(three.agents[1]["shared"]["updates"]) == 12


@pytest.mark.parametrize("observation", ["vector", "nres"])
def test_learning_computes_the_networks_acting_function(observation):
    args = Args(observation=observation, hidden=16)
    policy, value = make_networks(args, WORLD, [0, 1, 2], seed=1)
    env = WaterWorldTorchEnv(3, WORLD, seed=0)
    obs = env.rollout(5, break_when_any_done=False)["observation"].transpose(0, 1)  # [5, 3, D]
    for runs_first in (policy.module, value.module):  # its QNetwork's own (vmapped) call
        expected = runs_first.net(obs)
        torch.testing.assert_close(runs_first(obs), expected, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(runs_first(obs[0]), expected[0], rtol=1e-5, atol=1e-6)
    assert isinstance(policy.module, RunsFirst)


def test_learning_computes_the_pixel_networks_function():
    from neorl_torch.envs.tasks import world_config

    maze = world_config("watermaze")
    policy, value = make_networks(Args(observation="pixels"), maze, [0, 1, 2], seed=1)
    images = torch.rand(5, 3, 1, maze.image_size, maze.image_size, generator=torch.Generator()
                        .manual_seed(0))
    for runs_first in (policy.module, value.module):  # the grouped convolutions' call
        for x in (images, (images * 255).round().to(torch.uint8)):  # acting, stored
            torch.testing.assert_close(runs_first(x), runs_first.net(x), rtol=1e-5, atol=1e-6)


def test_gradients_are_clipped_by_each_runs_own_norm():
    g = torch.Generator().manual_seed(0)
    params = [torch.zeros(3, 4, 5, requires_grad=True), torch.zeros(3, 5, requires_grad=True)]
    grads = [torch.randn(p.shape, generator=g) * 0.05 for p in params]
    grads[0][0] *= 1e4  # run 0's gradient is huge
    grads[0][2] *= 20  # run 2's is over the limit too
    for p, grad in zip(params, grads, strict=True):
        p.grad = grad.clone()
    norms = clip_grad_norm_per_run(params, 0.5)
    for r in range(3):
        norm = torch.sqrt(sum(grad[r].square().sum() for grad in grads))
        torch.testing.assert_close(norms[r], norm)
        scale = min(1.0, 0.5 / (float(norm) + 1e-6))  # torch's clip_grad_norm_, for run r alone
        for p, grad in zip(params, grads, strict=True):
            torch.testing.assert_close(p.grad[r], grad[r] * scale)
    assert float(norms[0]) > 100 and float(norms[1]) < 0.5 < float(norms[2])


def _rollout(R, reward_scale):
    g = torch.Generator().manual_seed(5)
    obs = torch.rand(21, R, WORLD.observation_size, generator=g) * 200 + 20
    obs[..., 4 + 4::5] = 1.0  # the creeps' kind column
    false = torch.zeros(20, R, 1, dtype=torch.bool)
    reward = torch.randn(20, R, 1, generator=g) * reward_scale
    return TensorDict({"observation": obs[:-1], "action": torch.randint(0, 4, (20, R), generator=g),
                       "action_log_prob": torch.full((20, R), -1.386),
                       "next": {"observation": obs[1:], "reward": reward, "done": false,
                                "terminated": false}}, batch_size=[20, R])


def test_a_run_with_huge_gradients_does_not_change_another_runs_update():
    args = Args(hidden=16, rollout_steps=100, minibatches=2, epochs=2, normalize_advantage=False)

    def updated(reward_scale):
        policy, value = make_networks(args, WORLD, [0, 1], seed=1)
        learner = PPOLearner(args, policy, value, 1, [0, 1], False, 50)
        learner.update(_rollout(2, reward_scale))
        return learner.params

    calm, wild = updated(torch.tensor([1.0, 1.0]).view(1, 2, 1)), \
        updated(torch.tensor([1e5, 1.0]).view(1, 2, 1))
    for a, b in zip(calm, wild, strict=True):
        assert torch.equal(a[1], b[1])  # run 1 learned exactly as beside a calm run 0
    assert any(not torch.equal(a[0], b[0]) for a, b in zip(calm, wild, strict=True))


def test_figures_reach_the_logs():
    result = run(ChunkRequest(arm="PPO", kind="ppo", params=SMALL, run_ids=[0, 1], seed=3,
                              minutes=0.1, keep_logs=True))
    tags = {tag for record in result.logs if record[0] == "scalars" for tag in record[1]}
    for name in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction",
                 "value_estimate", "explained_variance"):
        assert f"losses/{name}" in tags


def _config(params, minutes=1.0, seed=3):
    return {"kind": "ppo", "arm": "test-ppo", "task": "waterworld", "params": params,
            "world": dataclasses.asdict(WORLD), "seed": seed, "minutes": minutes}


@pytest.mark.parametrize("observation", ["vector", "nres"])
def test_save_load_acts_and_learns_as_the_live_agent(tmp_path, observation, capsys):
    params = {**SMALL, "observation": observation}
    args, run_ids = Args(**params), [0, 1, 2]
    policy_net, value_net = make_networks(args, WORLD, run_ids, 3)
    draw = CategoricalDraw(3, run_ids)
    live = ActionRepeat(TensorDictSequential(policy_net, draw), args.action_repeat)
    learner = PPOLearner(args, policy_net, value_net, 3, run_ids, False, 50)
    learner.update(_rollout(3, torch.ones(1, 3, 1)))  # stands in for training: Adam has state
    env = WaterWorldTorchEnv(3, WORLD, seed=2, world_ids=run_ids)
    td = env.reset()
    for _ in range(3):  # the live policy stops mid-decision (3 of its 5 held steps)
        td = env.step(live(td)).get("next")
    for p in ppo_payloads(live, draw, learner, _config(params), run_ids, 100):
        write_agent_file(tmp_path / f"run_{p['run']:04d}.pt", p)
    loaded = load_agent(tmp_path)
    assert loaded.can_learn and loaded.run_ids == run_ids
    for a, b in zip(learner.params, loaded.learner.params, strict=True):
        assert torch.equal(a, b)
    assert loaded.learner.optimizer.state_dict()["state"][0]["exp_avg"].abs().sum() > 0
    for t in range(25):  # both on the same states: the same actions
        a, b = live(td.clone()).get("action"), loaded(td.clone()).get("action")
        assert torch.equal(a, b), f"step {t}"
        td = env.step(td.set("action", a)).get("next")
    # the learner's counters and moments go on: eval with learning makes updates
    main(["eval", str(tmp_path), "--minutes", "0.05"])
    assert "test-ppo (ppo, 3 runs)" in capsys.readouterr().out
    values = loaded.values_at(1, td)
    assert values.shape == (3, 4) and torch.equal(values[:, 0], values[:, 3])


def test_the_tuning_config_holds_24_settings_per_observation_on_a_tuning_seed():
    from pathlib import Path

    from neorl_torch.studies.spec import load_study

    study = load_study(Path(__file__).parents[2] / "configs" / "tuning-ppo.yaml")
    for observation in ("nres", "vector"):
        arms = [a for a in study.arms if a.params["observation"] == observation]
        assert len({json_key(a.params) for a in arms}) >= 24
        assert all(a.kind == "ppo" for a in arms)
    assert study.runs == 8 and study.minutes == 15 and study.seed in (1, 2)


def json_key(params):
    import json

    return json.dumps(params, sort_keys=True)


def test_a_maze_chunk_learns_on_pixels():
    from neorl_torch.envs.tasks import world_config

    params = {"observation": "pixels", "rollout_steps": 50, "minibatches": 2, "epochs": 1,
              "conv_channels": 4, "conv_hidden": 16}
    result = run(ChunkRequest(arm="PPO", kind="ppo", params=params, run_ids=[0, 1], seed=3,
                              minutes=0.05, task="watermaze", world=world_config("watermaze"),
                              save_agents=True))
    assert result.rewards.shape[0] == 2 and "escape_latency_s" in result.metrics
    assert int(result.agents[0]["shared"]["updates"]) == 3 * 2  # 3 rollouts x 1 epoch x 2
    assert result.agents[0]["state"]["policy.module.net.conv1.weight"].shape == (4, 1, 4, 4)


def test_the_study_runner_knows_the_cost_of_each_observation():
    from neorl_torch.studies import arms

    assert arms.chunk_cost("ppo", {"observation": "nres"}) is arms.CHUNK_COSTS["ppo-nres"]
    assert arms.chunk_cost("ppo", {}) is arms.CHUNK_COSTS["ppo-vector"]  # the default input
    assert arms.chunk_cost("ppo", {"observation": "pixels"}) is arms.CHUNK_COSTS["ppo-pixels"]
    assert "ppo" in arms.ARM_KINDS
