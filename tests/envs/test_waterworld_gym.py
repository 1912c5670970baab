"""The Gymnasium faces: registration, env checker, info keys, vector env, rejected actions."""

from __future__ import annotations

import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from waterworld_helpers import assert_same_state, park_creeps, snapshot

import neorl_torch.envs  # noqa: F401  (registers neorl_torch/WaterWorld-v0)
from neorl_torch.envs import (
    DEFAULT_EPISODE_STEPS,
    KIND_GREEN,
    KIND_RED,
    WaterWorldConfig,
    WaterWorldEngine,
    WaterWorldEnv,
    WaterWorldVectorEnv,
)

ENV_ID = "neorl_torch/WaterWorld-v0"
INFO_KEYS = {"caught", "contact_position", "contact_kind", "board_reset", "green_caught",
             "red_caught"}


def test_make_gives_a_waterworld_with_the_time_budget():
    env = gym.make(ENV_ID)
    assert isinstance(env.unwrapped, WaterWorldEnv)
    assert env.spec.max_episode_steps == DEFAULT_EPISODE_STEPS == 15 * 60 * 50
    obs, info = env.reset(seed=0)
    assert obs.shape == (19,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert set(info) == INFO_KEYS
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    assert isinstance(reward, float) and terminated is False and truncated is False
    assert set(info) == INFO_KEYS


def test_make_passes_config_fields():
    env = gym.make(ENV_ID, world_size=500.0, num_creeps=5)
    assert env.unwrapped.config == WaterWorldConfig(world_size=500.0, num_creeps=5)
    assert env.observation_space.shape == (4 + 5 * 5,)
    assert env.observation_space.high[0] == 500.0 - 24.0


def test_time_limit_truncates_the_continuing_task():
    env = gym.make(ENV_ID, max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(0)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_gymnasium_env_checker_passes_without_warnings(render_mode):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID, render_mode=render_mode).unwrapped)


def test_make_vec_with_vector_entry_point_gives_the_batched_env():
    envs = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(envs, WaterWorldVectorEnv)
    assert envs.engine.num_worlds == 4
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 19) and envs.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert reward.shape == terminated.shape == truncated.shape == (4,)
    assert not terminated.any()
    assert INFO_KEYS <= set(info) and all(info[f"_{key}"].all() for key in INFO_KEYS)


def test_single_env_with_world_index_equals_that_world_of_a_batch():
    seed, T = 5, 400
    actions = np.random.default_rng(seed).integers(0, 4, (T, 3))
    envs = WaterWorldVectorEnv(num_envs=3)
    singles = [gym.make(ENV_ID, world_index=b) for b in range(3)]
    batch_obs, _ = envs.reset(seed=seed)
    for b, env in enumerate(singles):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs, batch_obs[b])
    caught = 0
    for a in actions:
        batch_obs, batch_reward, _, _, batch_info = envs.step(a)
        for b, env in enumerate(singles):
            obs, reward, _, _, info = env.step(a[b])
            np.testing.assert_array_equal(obs, batch_obs[b])
            assert reward == batch_reward[b]
            for key in INFO_KEYS:
                np.testing.assert_array_equal(info[key], batch_info[key][b], err_msg=key)
        caught += int(batch_info["caught"].sum())
    assert caught > 5


def test_reset_without_seed_continues_the_random_stream():
    env = WaterWorldEnv()
    first, _ = env.reset(seed=3)
    second, _ = env.reset()
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, second)


def test_info_reports_the_caught_creep_where_and_what_it_was():
    env = WaterWorldEnv()
    env.reset(seed=0)
    engine = env.engine
    park_creeps(engine)
    engine.set_agent(0, (100.0, 100.0))
    engine.set_creep(0, 0, (110.0, 100.0), kind=KIND_RED)
    engine.set_creep(0, 2, (101.25, 120.0), kind=KIND_GREEN)
    obs, reward, _, _, info = env.step(2)
    np.testing.assert_array_equal(info["caught"], [True, False, True])
    np.testing.assert_allclose(info["contact_position"][[0, 2]], [[110.0, 100.0], [101.25, 120.0]])
    np.testing.assert_array_equal(info["contact_kind"], [KIND_RED, KIND_GREEN, KIND_GREEN])
    assert (info["green_caught"], info["red_caught"], reward) == (1, 1, 0.0)
    assert not info["board_reset"]  # creep 1 is a green that remains
    # The observation shows the fresh creeps, not the caught ones.
    np.testing.assert_array_equal(obs[4:].reshape(3, 5)[:, :2],
                                  engine.creep_position[0].astype(np.float32))
    assert not np.allclose(obs[4:6], [110.0, 100.0])


def test_vector_info_reports_catches_per_world():
    envs = WaterWorldVectorEnv(num_envs=2)
    envs.reset(seed=0)
    for b in range(2):
        park_creeps(envs.engine, b)
    envs.engine.set_agent(1, (100.0, 100.0))
    envs.engine.set_creep(1, 1, (110.0, 100.0), kind=KIND_RED)
    _, reward, _, _, info = envs.step(np.array([0, 2]))
    np.testing.assert_array_equal(info["caught"], [[False, False, False], [False, True, False]])
    np.testing.assert_array_equal(info["red_caught"], [0, 1])
    np.testing.assert_array_equal(info["green_caught"], [0, 0])
    np.testing.assert_array_equal(reward, [0.0, -1.0])
    np.testing.assert_allclose(info["contact_position"][1, 1], [110.0, 100.0])
    assert info["contact_kind"][1, 1] == KIND_RED


def test_vector_env_truncates_and_resets_in_the_same_step():
    envs = WaterWorldVectorEnv(num_envs=2, max_episode_steps=4, autoreset_mode="SameStep")
    envs.reset(seed=1)
    for t in range(1, 5):
        obs, _, terminated, truncated, info = envs.step(np.array([2, 2]))
        assert not terminated.any()
        if t < 4:
            assert not truncated.any() and not info["_final_obs"].any()
    assert truncated.all()
    # SAME_STEP autoreset: the returned observation is the fresh board, final_obs the last one.
    np.testing.assert_array_equal(obs[:, :4], [[125.0, 125.0, 0.0, 0.0]] * 2)
    assert info["_final_obs"].all()
    assert (info["final_obs"][:, 0] > 125.0 + 4 * 62.5 * 0.02).all()  # pushed E for 4 steps
    _, _, _, truncated, _ = envs.step(np.array([0, 0]))
    assert not truncated.any()  # the step counter restarted


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (4, "actions must be in 0..3 (0=N, 1=S, 2=E, 3=W), got [4] at worlds [0]"),
        (-1, "actions must be in 0..3 (0=N, 1=S, 2=E, 3=W), got [-1] at worlds [0]"),
        (np.nan, "actions must be finite, got [nan] at worlds [0]"),
        (1.5, "actions must be integers in 0..3, got [1.5] at worlds [0]"),
        ([0, 1], "action must be one integer in 0..3 (0=N, 1=S, 2=E, 3=W), got shape (2,)"),
        (np.array([2]), "action must be one integer in 0..3 (0=N, 1=S, 2=E, 3=W), got shape (1,)"),
        ("E", "actions must be integers in 0..3, got dtype <U1"),
        (True, "actions must be integers in 0..3, got dtype bool"),
    ],
)
def test_single_env_rejects_an_invalid_action_and_leaves_the_world_unchanged(action, message):
    env, twin = WaterWorldEnv(), WaterWorldEnv()
    for e in (env, twin):
        e.reset(seed=7)
        e.step(2)
    before = snapshot(env.engine)
    with pytest.raises(ValueError, match=re.escape(message)):
        env.step(action)
    assert_same_state(snapshot(env.engine), before)
    for a in np.random.default_rng(7).integers(0, 4, 100):
        np.testing.assert_array_equal(env.step(a)[0], twin.step(a)[0])


@pytest.mark.parametrize(
    ("actions", "message"),
    [
        (np.array([0, 4]), "actions must be in 0..3 (0=N, 1=S, 2=E, 3=W), got [4] at worlds [1]"),
        (np.array([0]), "actions must have shape (2,), one per world, got shape (1,)"),
        (np.array([0.0, np.nan]), "actions must be finite, got [nan] at worlds [1]"),
        (np.array([0.5, 1.0]), "actions must be integers in 0..3, got [0.5] at worlds [0]"),
    ],
)
def test_vector_env_rejects_invalid_actions_and_leaves_the_worlds_unchanged(actions, message):
    envs = WaterWorldVectorEnv(num_envs=2, max_episode_steps=3)
    envs.reset(seed=7)
    envs.step(np.array([1, 1]))
    envs.step(np.array([1, 1]))
    before = snapshot(envs.engine)
    with pytest.raises(ValueError, match=re.escape(message)):
        envs.step(actions)
    assert_same_state(snapshot(envs.engine), before)
    # The step counter did not advance either: the third valid step is the one that truncates.
    assert envs.step(np.array([1, 1]))[3].all()


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match=re.escape("call reset() before step()")):
        WaterWorldEnv().step(0)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: WaterWorldEnv(speed=3), "unknown WaterWorld parameters ['speed']"),
        (lambda: WaterWorldEnv(config=WaterWorldConfig(), world_size=100.0),
         "pass either config or WaterWorldConfig fields, not both"),
        (lambda: WaterWorldEnv(render_mode="ansi"), "'rgb_array'], got render_mode='ansi'"),
        (lambda: WaterWorldVectorEnv(render_mode="human"),
         "render_mode must be None or one of ['rgb_array'], got render_mode='human'"),
        (lambda: WaterWorldEnv(radius=0.0), "WaterWorldConfig.radius must be"),
        (lambda: WaterWorldVectorEnv(num_envs=2, max_episode_steps=0),
         "max_episode_steps must be None or an integer >= 1, got max_episode_steps=0"),
        (lambda: gym.make(ENV_ID, num_creeps=0), "got num_creeps=0"),
    ],
)
def test_invalid_arguments_raise_naming_them(make, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        make()


def test_vector_reset_rejects_per_world_seeds():
    envs = WaterWorldVectorEnv(num_envs=2)
    with pytest.raises(ValueError, match=re.escape("seed must be one int for the whole batch")):
        envs.reset(seed=[1, 2])


def test_render_returns_the_frame_in_rgb_array_mode():
    env = WaterWorldEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (250, 250, 3)
    np.testing.assert_array_equal(frame[125, 125], (60, 60, 140))  # the agent at the centre
    np.testing.assert_array_equal(frame, env.engine.render(0))
    assert WaterWorldEnv().render() is None
    envs = WaterWorldVectorEnv(num_envs=2, render_mode="rgb_array")
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and all(f.shape == (250, 250, 3) for f in frames)


def test_engine_of_the_single_env_is_world_zero_by_default():
    env = WaterWorldEnv()
    env.reset(seed=2)
    engine = WaterWorldEngine(num_worlds=1, seed=2)
    engine.reset()
    assert_same_state(snapshot(env.engine), snapshot(engine))


def test_an_unknown_keyword_is_a_type_error_as_python_says_it():
    # torchrl's GymEnv passes frameskip and retries without it on exactly this TypeError.
    with pytest.raises(TypeError, match=re.escape("unexpected keyword argument 'frameskip'")):
        gym.make(ENV_ID, frameskip=1)
    with pytest.raises(TypeError, match=re.escape("unexpected keyword argument 'colour'")):
        WaterWorldVectorEnv(2, colour="red")
    with pytest.raises(ValueError, match=re.escape("allowed: ['agent_acceleration'")):
        WaterWorldEnv(speed=3)  # still a ValueError, like every other bad parameter


@pytest.mark.parametrize("config", [{"world_size": 100.0}, "world_size=100"])
def test_config_of_the_wrong_type_is_refused_by_name(config):
    with pytest.raises(ValueError, match=re.escape("config must be a WaterWorldConfig")):
        WaterWorldEnv(config=config)


@pytest.mark.parametrize("seed", [np.int64(5), np.uint8(5)])
def test_single_env_takes_numpy_integer_seeds_like_the_vector_env(seed):
    obs, _ = WaterWorldEnv().reset(seed=seed)
    np.testing.assert_array_equal(obs, WaterWorldEnv().reset(seed=5)[0])
    np.testing.assert_array_equal(obs, WaterWorldVectorEnv(1).reset(seed=seed)[0][0])


@pytest.mark.parametrize("seed", [-1, 1.5, True, "5", [5]])
def test_single_env_refuses_other_seeds_naming_them(seed):
    with pytest.raises(ValueError, match=re.escape(f"got seed={seed!r}")):
        WaterWorldEnv().reset(seed=seed)


@pytest.mark.parametrize("world_index", [-1, 1.0, True, "0", 2**20])
def test_world_index_must_be_a_small_integer(world_index):
    with pytest.raises(ValueError, match=r"world_index|world_ids"):
        WaterWorldEnv(world_index=world_index)


def test_human_render_without_pygame_names_the_extra(monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "pygame", None)  # import pygame fails
    with pytest.raises(gym.error.DependencyNotInstalled,
                       match=re.escape('pip install "neorl-torch[render]"')):
        WaterWorldEnv(render_mode="human")


def test_human_render_shows_frames_in_a_pygame_window(monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = WaterWorldEnv(render_mode="human", steps_per_second=1000)
    env.reset(seed=0)
    for _ in range(3):
        env.step(2)
    assert env.render() is None
    env.close()


def test_frames_show_the_walls():
    env = WaterWorldEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    wall = np.array([90, 90, 90])
    for edge in (frame[0], frame[-1], frame[:, 0], frame[:, -1]):
        # The walls run along every edge (a creep against a wall may cover a little of one).
        assert (edge == wall).all(axis=-1).mean() > 0.5
    assert not (frame[10:-10, 10:-10] == wall).all(axis=-1).any()
