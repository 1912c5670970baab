"""The torchrl face: specs, keys of a catch, rejected actions, and agreement with the gym faces."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs, step_mdp
from waterworld_helpers import assert_same_state, park_creeps, snapshot

from neorl_torch import keys
from neorl_torch.envs import KIND_GREEN, KIND_RED, WaterWorldEnv, WaterWorldVectorEnv
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv

STATE_AND_EVENTS = (keys.OBSERVATION, *keys.STATE_KEYS, *keys.EVENT_KEYS)


@pytest.mark.parametrize("num_worlds", [1, 5])
def test_check_env_specs_passes(num_worlds):
    check_env_specs(WaterWorldTorchEnv(num_worlds, seed=0), seed=0)


def test_rollout_has_batch_and_time_dims_and_never_ends():
    env = WaterWorldTorchEnv(4, seed=0)
    rollout = env.rollout(50, break_when_any_done=False)
    assert rollout.batch_size == torch.Size([4, 50])
    assert rollout["next", keys.REWARD].shape == (4, 50, 1)
    assert rollout["next", keys.CREEP_POSITION].shape == (4, 50, 3, 2)
    assert not rollout["next", keys.DONE].any() and not rollout["next", keys.TERMINATED].any()
    # next at t is the root at t + 1.
    torch.testing.assert_close(rollout["next", keys.OBSERVATION][:, :-1],
                               rollout[keys.OBSERVATION][:, 1:], rtol=0, atol=0)


def test_every_step_lies_in_the_specs():
    env = WaterWorldTorchEnv(6, seed=1)
    td = env.reset()
    generator = torch.Generator().manual_seed(1)
    for _ in range(500):
        td[keys.ACTION] = torch.randint(0, 4, (6,), generator=generator)
        td = env.step(td)
        assert env.full_observation_spec.is_in(td["next"].select(*env.full_observation_spec.keys()))
        assert env.reward_spec.is_in(td["next", keys.REWARD])
        td = step_mdp(td)


def test_structured_keys_are_views_of_the_flat_observation_layout():
    env = WaterWorldTorchEnv(2, seed=3)
    td = env.reset()
    obs = td[keys.OBSERVATION]
    torch.testing.assert_close(td[keys.AGENT_POSITION], obs[:, 0:2])
    torch.testing.assert_close(td[keys.AGENT_VELOCITY], obs[:, 2:4])
    per_creep = obs[:, 4:].view(2, 3, 5)
    torch.testing.assert_close(td[keys.CREEP_POSITION], per_creep[..., 0:2])
    torch.testing.assert_close(td[keys.CREEP_VELOCITY], per_creep[..., 2:4])
    torch.testing.assert_close(per_creep[..., 4], 1.0 - 2.0 * td[keys.CREEP_KIND].float())
    # At a reset nothing was caught, and the contact fields show the creeps where they are.
    assert not td[keys.CAUGHT].any() and not td[keys.BOARD_RESET].any()
    torch.testing.assert_close(td[keys.CONTACT_POSITION], td[keys.CREEP_POSITION])
    torch.testing.assert_close(td[keys.CONTACT_KIND], td[keys.CREEP_KIND])


def test_catch_is_reported_under_the_event_keys():
    env = WaterWorldTorchEnv(2, seed=0)
    td = env.reset()
    for b in range(2):
        park_creeps(env.engine, b)
    env.engine.set_agent(1, (100.0, 100.0))
    env.engine.set_creep(1, 0, (110.0, 100.0), kind=KIND_GREEN)
    env.engine.set_creep(1, 2, (101.25, 80.0), kind=KIND_RED)
    td[keys.ACTION] = torch.tensor([3, 2])
    out = env.step(td)["next"]
    assert out[keys.CAUGHT].tolist() == [[False, False, False], [True, False, True]]
    torch.testing.assert_close(out[keys.REWARD], torch.tensor([[0.0], [0.0]]))
    assert out[keys.CONTACT_KIND][1].tolist() == [KIND_GREEN, KIND_GREEN, KIND_RED]
    torch.testing.assert_close(out[keys.CONTACT_POSITION][1, [0, 2]],
                               torch.tensor([[110.0, 100.0], [101.25, 80.0]]))
    assert not out[keys.BOARD_RESET].any()  # creep 1 of world 1 is a green that remains
    # The state keys already show the replacement creeps.
    assert not torch.allclose(out[keys.CREEP_POSITION][1, 0], torch.tensor([110.0, 100.0]))
    torch.testing.assert_close(out[keys.CREEP_POSITION],
                               torch.from_numpy(env.engine.creep_position).float())


def test_board_reset_is_reported():
    env = WaterWorldTorchEnv(1, seed=0)
    td = env.reset()
    for slot, where in enumerate([(200.0, 40.0), (40.0, 200.0), (210.0, 210.0)]):
        env.engine.set_creep(0, slot, where, kind=KIND_RED)
    td[keys.ACTION] = torch.tensor([0])
    out = env.step(td)["next"]
    assert out[keys.BOARD_RESET].tolist() == [True]
    assert out[keys.REWARD].item() == 0.0
    torch.testing.assert_close(out[keys.AGENT_POSITION], torch.tensor([[125.0, 125.0]]))
    torch.testing.assert_close(out[keys.AGENT_VELOCITY], torch.zeros(1, 2))


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (torch.tensor([1, 4]),
         "actions must be in 0..3 (0=N, 1=S, 2=E, 3=W), got [4] at worlds [1]"),
        (torch.tensor([[1], [2]]), "actions must have shape (2,), one per world, got shape (2, 1)"),
        (torch.tensor([1.0, float("nan")]), "actions must be finite, got [nan] at worlds [1]"),
        (torch.tensor([1.5, 2.0]), "actions must be integers in 0..3, got [1.5] at worlds [0]"),
    ],
)
def test_invalid_action_raises_and_leaves_the_worlds_unchanged(action, message):
    env = WaterWorldTorchEnv(2, seed=4)
    td = env.reset()
    td[keys.ACTION] = torch.tensor([2, 3])
    td = step_mdp(env.step(td))
    before = snapshot(env.engine)
    bad = td.clone(recurse=False)
    bad.set(keys.ACTION, action)
    with pytest.raises(ValueError, match=re.escape(message)):
        env.step(bad)
    assert_same_state(snapshot(env.engine), before)


def test_set_seed_equals_the_constructor_seed():
    seeded = WaterWorldTorchEnv(3, seed=17)
    later = WaterWorldTorchEnv(3)
    later.set_seed(17)
    a, b = seeded.reset(), later.reset()
    assert (a == b).all()


def test_reset_with_a_mask_starts_only_those_worlds_afresh():
    env = WaterWorldTorchEnv(3, seed=2)
    td = env.reset()
    for _ in range(20):
        td[keys.ACTION] = torch.tensor([2, 1, 3])
        td = step_mdp(env.step(td))
    before = snapshot(env.engine)
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    out = env.reset(td)
    after = snapshot(env.engine)
    for key in before:
        np.testing.assert_array_equal(after[key][[0, 2]], before[key][[0, 2]], err_msg=key)
    np.testing.assert_array_equal(after["agent_position"][1], [125.0, 125.0])
    torch.testing.assert_close(out[keys.OBSERVATION], torch.from_numpy(after["observation"]))


def test_gym_single_vector_and_torchrl_faces_agree_step_for_step():
    seed, B, T = 23, 3, 400
    actions = np.random.default_rng(seed).integers(0, 4, (T, B))
    singles = [WaterWorldEnv(world_index=b) for b in range(B)]
    vector = WaterWorldVectorEnv(num_envs=B)
    torch_env = WaterWorldTorchEnv(B, seed=seed)

    single_obs = np.stack([env.reset(seed=seed)[0] for env in singles])
    vector_obs, _ = vector.reset(seed=seed)
    td = torch_env.reset()
    np.testing.assert_array_equal(single_obs, vector_obs)
    np.testing.assert_array_equal(td[keys.OBSERVATION].numpy(), vector_obs)

    caught = 0
    for a in actions:
        steps = [env.step(int(a[b])) for b, env in enumerate(singles)]
        vector_obs, vector_reward, _, _, info = vector.step(a)
        td[keys.ACTION] = torch.from_numpy(a)
        td = torch_env.step(td)
        out = td["next"]
        np.testing.assert_array_equal(np.stack([s[0] for s in steps]), vector_obs)
        np.testing.assert_array_equal([s[1] for s in steps], vector_reward)
        np.testing.assert_array_equal(out[keys.OBSERVATION].numpy(), vector_obs)
        np.testing.assert_array_equal(out[keys.REWARD].numpy()[:, 0], vector_reward)
        np.testing.assert_array_equal(out[keys.CAUGHT].numpy(), info["caught"])
        np.testing.assert_array_equal(out[keys.CONTACT_KIND].numpy(), info["contact_kind"])
        np.testing.assert_array_equal(out[keys.BOARD_RESET].numpy(), info["board_reset"])
        np.testing.assert_array_equal(out[keys.CONTACT_POSITION].numpy(),
                                      info["contact_position"].astype(np.float32))
        for b, s in enumerate(steps):
            np.testing.assert_array_equal(s[4]["contact_position"], info["contact_position"][b])
        caught += int(info["caught"].sum())
        td = step_mdp(td)
    assert caught > 10


def test_rollout_keeps_the_tensors_of_every_step_apart():
    # The env hands out views of fresh buffers each step, never of a reused one: a learner that
    # keeps a step's tensordict must not see it change later.
    env = WaterWorldTorchEnv(2, seed=5)
    td = env.reset()
    td[keys.ACTION] = torch.tensor([2, 2])
    first = env.step(td)
    kept = first["next", keys.OBSERVATION].clone()
    td = step_mdp(first)
    for _ in range(5):
        td[keys.ACTION] = torch.tensor([1, 1])
        td = step_mdp(env.step(td))
    torch.testing.assert_close(first["next", keys.OBSERVATION], kept, rtol=0, atol=0)


def test_two_worlds_with_one_id_are_refused_not_overlaid():
    # World ids place worlds in one pymunk space; two worlds with one id were
    # laid on top of each other and touched each other's bodies.
    with pytest.raises(ValueError, match=re.escape(
            "world_ids must be distinct (each id is one place in the shared space), got [0, 0] "
            "with [0] more than once")):
        WaterWorldTorchEnv(2, world_ids=[0, 0])
    with pytest.raises(ValueError, match="world_ids must be distinct"):
        WaterWorldTorchEnv(3, world_ids=np.array([5, 2, 5]))
    # Distinct ids in any order still equal the lone worlds.
    env = WaterWorldTorchEnv(2, seed=4, world_ids=[7, 2])
    lone = WaterWorldTorchEnv(1, seed=4, world_ids=[2])
    td, lone_td = env.reset(), lone.reset()
    for _ in range(50):
        td["action"] = torch.tensor([1, 2])
        lone_td["action"] = torch.tensor([2])
        td = step_mdp(env.step(td))
        lone_td = step_mdp(lone.step(lone_td))
        assert torch.equal(td["observation"][1], lone_td["observation"][0])


def test_an_unknown_keyword_is_a_type_error_on_the_torchrl_faces():
    with pytest.raises(TypeError, match=re.escape("unexpected keyword argument 'frameskip'")):
        WaterWorldTorchEnv(2, frameskip=4)
