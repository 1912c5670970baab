"""Property-based fuzzing of the env faces: parameters, world ids, seeds, actions, autoreset.

The only outcomes allowed: it works (and then the worlds stay within their observation space), or
the project's documented error (``ValueError``; ``TypeError`` for an unknown keyword) with a
message naming the input. Profiles: tests/conftest.py (``HYPOTHESIS_PROFILE=thorough`` for long
runs).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from neorl_torch.envs import WaterWorldConfig, WaterWorldEnv, WaterWorldVectorEnv  # noqa: E402
from neorl_torch.envs.engine import WaterWorldEngine  # noqa: E402
from neorl_torch.envs.watermaze import WaterMazeConfig, WaterMazeTorchEnv  # noqa: E402

FIELDS = [f.name for f in dataclasses.fields(WaterWorldConfig)]
MAZE_FIELDS = [f.name for f in dataclasses.fields(WaterMazeConfig)]

#: Values of every kind YAML or a careless caller could hand in.
anything = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.integers(-3, 300),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(0.01, 2000.0),
    st.text(max_size=5),
    st.lists(st.floats(0, 300), max_size=3),
)


def _named(message: str, names: list[str]) -> bool:
    return any(name in message for name in names)


def _run_a_little(env: WaterWorldEnv, actions: list[int]) -> None:
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for a in actions:
        obs, reward, *_ = env.step(a)
        assert np.isfinite(obs).all() and math.isfinite(reward)
        assert env.observation_space.contains(obs), obs


@given(params=st.dictionaries(st.sampled_from([*FIELDS, "speed", "frameskip"]), anything,
                              max_size=4),
       actions=st.lists(st.integers(0, 3), max_size=30))
def test_env_parameters_work_or_are_refused_by_name(params, actions):
    try:
        env = WaterWorldEnv(**params)
    except TypeError as error:  # only for an unknown keyword (also a ValueError)
        assert isinstance(error, ValueError)
        assert "unexpected keyword argument" in str(error)
        return
    except ValueError as error:
        assert _named(str(error), list(params)), (params, error)
        return
    _run_a_little(env, actions)


@given(params=st.dictionaries(st.sampled_from(MAZE_FIELDS), anything, max_size=3),
       num_worlds=st.integers(1, 3))
def test_maze_parameters_work_or_are_refused_by_name(params, num_worlds):
    try:
        env = WaterMazeTorchEnv(num_worlds, seed=0, **params)
    except ValueError as error:
        assert _named(str(error), list(params)), (params, error)
        return
    td = env.rollout(5)
    assert td["pixels"].isfinite().all()
    assert ((td["pixels"] >= 0) & (td["pixels"] <= 1)).all()


@given(world_ids=st.one_of(
    st.lists(st.integers(-5, 2**21), min_size=1, max_size=5),
    st.lists(anything, min_size=1, max_size=3),
))
def test_world_ids_work_or_are_refused(world_ids):
    try:
        engine = WaterWorldEngine(num_worlds=len(world_ids), seed=1, world_ids=world_ids)
    except ValueError as error:
        assert "world_ids" in str(error)
        return
    assert len(set(engine.world_ids.tolist())) == len(world_ids)
    engine.reset()
    engine.step(np.zeros(len(world_ids), dtype=np.int64))


@given(seed=anything)
def test_seeds_work_or_are_refused_by_name(seed):
    for env in (WaterWorldEnv(), WaterWorldVectorEnv(2)):
        try:
            env.reset(seed=seed)
        except ValueError as error:
            assert "seed" in str(error)


actions_like = st.one_of(
    anything,
    st.integers(0, 3),
    st.lists(st.integers(-2, 5), max_size=3),
    st.lists(st.floats(allow_nan=True), max_size=3),
)


@given(action=actions_like)
def test_a_bad_action_is_refused_and_changes_nothing(action):
    env, twin = WaterWorldEnv(), WaterWorldEnv()
    for e in (env, twin):
        e.reset(seed=3)
    try:
        obs = env.step(action)[0]
    except ValueError as error:
        assert "action" in str(error)
        np.testing.assert_array_equal(env.engine.observation(), twin.engine.observation())
        return
    # Accepted: it was one of the four actions (an int, or a float holding one).
    a = np.asarray(action)
    assert a.dtype.kind in "iuf" and a.shape == () and float(a) in (0.0, 1.0, 2.0, 3.0)
    np.testing.assert_array_equal(obs, twin.step(int(a))[0])


@given(mode=st.sampled_from(["NextStep", "SameStep", "Disabled"]),
       horizon=st.integers(1, 6),
       script=st.lists(st.one_of(st.integers(0, 3), st.just("reset"), st.just("mask")),
                       max_size=25))
def test_vector_env_autoreset_keeps_its_promises(mode, horizon, script):
    B = 2
    envs = WaterWorldVectorEnv(B, max_episode_steps=horizon, autoreset_mode=mode)
    envs.reset(seed=5)
    since_reset = np.zeros(B, dtype=int)  # steps since each world's (auto)reset
    pending = np.zeros(B, dtype=bool)  # truncated, not yet reset
    for item in script:
        if item == "reset":
            envs.reset(seed=5)
            since_reset[:], pending[:] = 0, False
            continue
        if item == "mask":
            mask = pending.copy()
            envs.reset(options={"reset_mask": mask})
            since_reset[mask], pending[mask] = 0, False
            continue
        if mode == "Disabled" and pending.any():
            with pytest.raises(RuntimeError, match="were truncated"):
                envs.step(np.full(B, item))
            continue
        obs, reward, terminated, truncated, _ = envs.step(np.full(B, item))
        assert envs.observation_space.contains(obs) and not terminated.any()
        if mode == "NextStep" and pending.any():
            assert (reward[pending] == 0).all() and not truncated[pending].any()
            np.testing.assert_array_equal(obs[pending, :4], [[125.0, 125.0, 0.0, 0.0]]
                                          * int(pending.sum()))
            others = ~pending
            since_reset[pending] = 0  # reset in this step, not stepped
            since_reset[others] += 1
            np.testing.assert_array_equal(truncated[others], since_reset[others] >= horizon)
            pending = truncated.copy()
            continue
        since_reset += 1
        np.testing.assert_array_equal(truncated, since_reset >= horizon)
        if mode == "SameStep":
            since_reset[truncated] = 0
        else:
            pending = truncated.copy()
