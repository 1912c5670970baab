"""The env faces with their clients, the real libraries: stable-baselines3 on the Gymnasium face,
torchrl's GymEnv / GymWrapper on it, and torchrl's ParallelEnv and QValueActor on the torchrl
face."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs import GymEnv, GymWrapper, ParallelEnv
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MLP, QValueActor

import neorl_torch.envs  # noqa: F401  (registers neorl_torch/WaterWorld-v0)
from neorl_torch.envs import WaterWorldVectorEnv
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv

ENV_ID = "neorl_torch/WaterWorld-v0"


def test_stable_baselines3_checks_and_trains_ppo_and_dqn():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    check_env(gym.make(ENV_ID).unwrapped)
    env = gym.make(ENV_ID, max_episode_steps=500)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small nets: one thread is the fastest and leaves the other core
    try:
        ppo = sb3.PPO("MlpPolicy", env, n_steps=256, batch_size=128, n_epochs=1, seed=0,
                      device="cpu")
        ppo.learn(total_timesteps=2048)
        dqn = sb3.DQN("MlpPolicy", env, learning_starts=1000, buffer_size=4000, train_freq=8,
                      seed=0, device="cpu")
        dqn.learn(total_timesteps=2048)
    finally:
        torch.set_num_threads(threads)
    assert ppo.num_timesteps == 2048
    assert dqn.num_timesteps == 2048 and dqn._n_updates > 0
    # Four episodes of 500 steps went by: the time limit truncates and SB3 resets.
    assert len(dqn.ep_info_buffer) == 4
    obs, _ = env.reset(seed=1)
    for model in (ppo, dqn):
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(int(action))
        env.step(action)  # SB3's numpy action is a valid one


def test_torchrl_gym_env_makes_the_registered_env():
    # torchrl passes frameskip and drops it on the TypeError an unknown keyword raises.
    env = GymEnv(ENV_ID)
    check_env_specs(env)
    td = env.rollout(20)
    assert td["observation"].shape == (20, 19) and td["next", "reward"].shape == (20, 1)


@pytest.mark.parametrize("mode", ["SameStep", "Disabled"])
def test_torchrl_gym_wrapper_takes_the_vector_env(mode):
    env = GymWrapper(WaterWorldVectorEnv(2, max_episode_steps=5, autoreset_mode=mode))
    td = env.rollout(12, break_when_any_done=False)
    assert td["observation"].shape == (2, 12, 19)
    truncated = td["next", "truncated"].squeeze(-1)
    assert truncated[:, 4].all() and truncated[:, 9].all() and truncated.sum() == 4
    # After each truncation the next root is a fresh board: the agent at the centre at rest.
    np.testing.assert_array_equal(td["observation"][:, 5, :4].numpy(),
                                  [[125.0, 125.0, 0.0, 0.0]] * 2)


def _waterworld_pair() -> WaterWorldTorchEnv:
    return WaterWorldTorchEnv(2, seed=0)


def test_torchrl_parallel_env_and_q_value_actor_on_the_torchrl_face():
    env = ParallelEnv(2, _waterworld_pair, mp_start_method="fork")
    try:
        env.set_seed(0)
        check_env_specs(env)
        # A batched env's action_spec is [2, 2]; QValueActor wants the spec of one action.
        spec = env.action_spec_unbatched
        assert spec.shape == torch.Size([]) and spec.n == 4
        actor = QValueActor(MLP(in_features=19, out_features=4, num_cells=[16]),
                            in_keys=["observation"], spec=spec)
        td = env.rollout(8, actor)
        assert td.batch_size == torch.Size([2, 2, 8])
        # Categorical spec: the greedy action's index, as the env takes it.
        assert td["action"].shape == (2, 2, 8) and td["action"].dtype == torch.int64
        assert ((td["action"] >= 0) & (td["action"] < 4)).all()
        assert "action_value" in td.keys()
    finally:
        env.close()
