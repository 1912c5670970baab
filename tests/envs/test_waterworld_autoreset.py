"""The vector env's autoreset modes (NEXT_STEP by default, SAME_STEP, DISABLED), and Gymnasium's
vector wrappers on it."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers.vector import DtypeObservation, NormalizeObservation

import neorl_torch.envs  # noqa: F401  (registers neorl_torch/WaterWorld-v0)
from neorl_torch.envs import WaterWorldVectorEnv

ENV_ID = "neorl_torch/WaterWorld-v0"
CENTRE_AT_REST = [125.0, 125.0, 0.0, 0.0]


def test_next_step_is_the_default_and_is_announced():
    envs = WaterWorldVectorEnv(num_envs=2)
    assert envs.autoreset_mode == AutoresetMode.NEXT_STEP
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    made = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP)
    assert made.autoreset_mode == made.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert WaterWorldVectorEnv(autoreset_mode="Disabled").autoreset_mode == AutoresetMode.DISABLED
    assert WaterWorldVectorEnv(autoreset_mode="same_step").autoreset_mode == (
        AutoresetMode.SAME_STEP
    )


def test_next_step_resets_in_the_step_after_the_truncation_and_draws_the_same_board():
    T = 5
    rng = np.random.default_rng(3)
    actions = rng.integers(0, 4, (3 * T, 2))
    nxt = WaterWorldVectorEnv(num_envs=2, max_episode_steps=T)
    same = WaterWorldVectorEnv(num_envs=2, max_episode_steps=T, autoreset_mode="SameStep")
    nxt.reset(seed=11)
    same.reset(seed=11)
    for t in range(T):
        obs, reward, terminated, truncated, info = nxt.step(actions[t])
        s_obs, s_reward, _, s_truncated, s_info = same.step(actions[t])
        np.testing.assert_array_equal(reward, s_reward)
        np.testing.assert_array_equal(truncated, s_truncated)
    assert truncated.all() and not terminated.any() and "final_obs" not in info
    # NEXT_STEP returns the last observation of the episode, SAME_STEP keeps it in final_obs.
    np.testing.assert_array_equal(obs, s_info["final_obs"])
    # The next step resets instead of stepping: the action is ignored, reward 0, no flags, and the
    # fresh board is the one SAME_STEP drew when it truncated.
    obs, reward, terminated, truncated, info = nxt.step(np.array([2, 2]))
    np.testing.assert_array_equal(obs, s_obs)
    np.testing.assert_array_equal(obs[:, :4], [CENTRE_AT_REST] * 2)
    np.testing.assert_array_equal(reward, [0.0, 0.0])
    assert not terminated.any() and not truncated.any()
    assert not info["caught"].any() and not info["board_reset"].any()
    # From there on both modes walk the same worlds, and truncate again after T steps.
    for t in range(T, 2 * T):
        obs, reward, _, truncated, _ = nxt.step(actions[t])
        s_obs, s_reward, _, s_truncated, _ = same.step(actions[t])
        if t < 2 * T - 1:
            np.testing.assert_array_equal(obs, s_obs)
        np.testing.assert_array_equal(reward, s_reward)
        np.testing.assert_array_equal(truncated, s_truncated)
    assert truncated.all()


def test_disabled_waits_for_a_masked_reset():
    envs = WaterWorldVectorEnv(num_envs=3, max_episode_steps=2, autoreset_mode="Disabled")
    envs.reset(seed=0)
    envs.step(np.array([2, 2, 2]))
    obs, _, _, truncated, _ = envs.step(np.array([2, 2, 2]))
    assert truncated.all()
    with pytest.raises(RuntimeError, match=re.escape("worlds [0, 1, 2] were truncated")):
        envs.step(np.array([0, 0, 0]))
    mask = np.array([True, False, True])
    reset_obs, _ = envs.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(reset_obs[mask, :4], [CENTRE_AT_REST] * 2)
    np.testing.assert_array_equal(reset_obs[1], obs[1])  # world 1 was left as it was
    with pytest.raises(RuntimeError, match=re.escape("worlds [1] were truncated")):
        envs.step(np.array([0, 0, 0]))
    envs.reset(options={"reset_mask": ~mask})
    envs.step(np.array([0, 0, 0]))


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: WaterWorldVectorEnv(autoreset_mode="sometimes"),
         "autoreset_mode must be an AutoresetMode or one of ['NextStep', 'SameStep', 'Disabled'], "
         "got autoreset_mode='sometimes'"),
        (lambda: WaterWorldVectorEnv(max_episode_steps=True),
         "max_episode_steps must be None or an integer >= 1, got max_episode_steps=True"),
        (lambda: WaterWorldVectorEnv(2).reset(options={"reset_mask": [True]}),
         "options['reset_mask'] must be a bool array of shape (2,), got [True]"),
        (lambda: WaterWorldVectorEnv(2).reset(options={"mask": 1}),
         "options must be None or {'reset_mask': bool array of shape (2,)}, got options="),
        (lambda: WaterWorldVectorEnv(2).reset(seed=1, options={"reset_mask": np.ones(2, bool)}),
         "takes no seed"),
        (lambda: WaterWorldVectorEnv(2).reset(seed=-1), "got seed=-1"),
    ],
)
def test_bad_vector_arguments_raise_naming_them(make, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        make()


def test_gymnasium_vector_wrappers_take_the_default_env():
    envs = DtypeObservation(NormalizeObservation(WaterWorldVectorEnv(4, max_episode_steps=50)),
                            np.float64)
    obs, _ = envs.reset(seed=0)
    assert obs.dtype == np.float64 and obs.shape == (4, 19)
    rng = np.random.default_rng(0)
    for _ in range(120):  # two truncations and their resets
        obs, *_ = envs.step(rng.integers(0, 4, 4))
    assert np.isfinite(obs).all()
    assert np.abs(obs.mean()) < 3  # normalised, not raw pixels
    # Gymnasium refuses SAME_STEP in these wrappers; the env says which mode it is in.
    with pytest.raises(ValueError, match="NEXT_STEP or DISABLED"):
        NormalizeObservation(WaterWorldVectorEnv(2, autoreset_mode="SameStep"))


def test_sync_vectorisation_takes_the_default_too():
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync")
    envs = NormalizeObservation(envs)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 19)
