"""Linear Q's learner, policy and checks against hand-computed values (fast: no game is played).

Written against mutation testing (docs/reliability.md, "Mutation testing"): the game-minute
tests (tests/baselines/test_baselines.py, test_lean_arms.py) hold the lean loop to the Collector
loop, twin against twin; these pin the update rule, the policy and the refusals themselves.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from neorl_torch import keys
from neorl_torch.agent.random import run_keys, uniform
from neorl_torch.baselines import linear_q
from neorl_torch.baselines.nres_features import NRESFeatures
from neorl_torch.config import ConfigError
from neorl_torch.envs.config import WaterWorldConfig


class TableFeatures:
    """A stand-in feature map: states carry their active features and values directly."""

    num_features = 5

    def __call__(self, state):
        return state.get("index"), state.get("value")


def agent(alpha=0.5, gamma=0.5, epsilon=0.0, runs=2, actions=3, seed=7):
    return linear_q.LinearQ(TableFeatures(), runs, alpha, gamma, epsilon, seed,
                            list(range(runs)), num_actions=actions)


def test_q_is_the_signed_sum_of_the_active_features_weights():
    q = agent()
    q.W[0] = torch.arange(15.0).view(3, 5)  # W[a, f] = 5 a + f
    q.W[1] = -1.0
    index = torch.tensor([[1, 3], [0, 0]])
    value = torch.tensor([[1.0, -1.0], [1.0, 1.0]])
    # run 0: W[a, 1] - W[a, 3] = -2 for every a; run 1: two copies of -1
    torch.testing.assert_close(q.q_values(index, value), torch.tensor([[-2.0] * 3, [-2.0] * 3]))
    value = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    torch.testing.assert_close(q.q_values(index, value),
                               torch.tensor([[1.0, 6.0, 11.0], [-1.0, -1.0, -1.0]]))


def _batch(index, value, next_index, next_value, action):
    R, T = action.shape
    return TensorDict({
        "index": index, "value": value, keys.ACTION: action,
        keys.NEXT: TensorDict({"index": next_index, "value": next_value}, batch_size=[R, T]),
    }, batch_size=[R, T])


def test_learn_steps_each_transition_in_time_order_by_alpha_over_n():
    q = agent(alpha=0.5, gamma=0.5, runs=1, actions=2)
    q.W[0, 1, 2] = 4.0  # Q(s', 1) = 4 where s' has feature 2
    # step 0: s = features (0, 1), action 0, reward 1, s' = (2, 2)/2 signs (+1, 0)
    # step 1: s = features (0, 3) with signs (+1, -1), action 0, reward 0, s' the same as step 0's
    index = torch.tensor([[[0, 1], [0, 3]]])
    value = torch.tensor([[[1.0, 1.0], [1.0, -1.0]]])
    next_index = torch.tensor([[[2, 2], [2, 2]]])
    next_value = torch.tensor([[[1.0, 0.0], [1.0, 0.0]]])
    action = torch.tensor([[0, 0]])
    reward = torch.tensor([[1.0, 0.0]])
    delta = q.learn(_batch(index, value, next_index, next_value, action), reward)
    # step 0: delta = 1 + 0.5 * 4 - 0 = 3; W[0, 0] and W[0, 1] += 0.5 / 2 * 3 = 0.75
    # step 1: Q(s, 0) = W[0, 0] - W[0, 3] = 0.75; delta = 0 + 2 - 0.75 = 1.25;
    #         W[0, 0] += 0.3125, W[0, 3] -= 0.3125
    torch.testing.assert_close(delta, torch.tensor([[3.0, 1.25]]))
    torch.testing.assert_close(q.W[0, 0], torch.tensor([1.0625, 0.75, 0.0, -0.3125, 0.0]))
    torch.testing.assert_close(q.W[0, 1], torch.tensor([0.0, 0.0, 4.0, 0.0, 0.0]))


def test_learn_adds_up_a_feature_active_twice_and_keeps_runs_apart():
    q = agent(alpha=1.0, gamma=0.0, runs=2, actions=2)
    index = torch.tensor([[[4, 4]], [[1, 2]]])
    value = torch.ones(2, 1, 2)
    action = torch.tensor([[1], [0]])
    delta = q.learn(_batch(index, value, index, value, action), torch.tensor([[2.0], [-4.0]]))
    torch.testing.assert_close(delta, torch.tensor([[2.0], [-4.0]]))
    want = torch.zeros(2, 2, 5)
    want[0, 1, 4] = 2.0  # two halves of delta 2 on one feature: Q(s, 1) moves by the whole delta
    want[1, 0, 1] = want[1, 0, 2] = -2.0
    torch.testing.assert_close(q.W, want)


def _state(index, value):
    return TensorDict({"index": index, "value": value}, batch_size=[index.shape[0]])


def test_the_policy_is_greedy_with_random_ties_and_draws_from_its_counter():
    q = agent(epsilon=0.0, runs=2, actions=3)
    q.W[0, 2, 0] = 1.0  # run 0: action 2 is best
    # run 1: actions 0 and 1 tie at 1, action 2 is worse
    q.W[1, 0, 0] = q.W[1, 1, 0] = 1.0
    state = _state(torch.zeros(2, 1, dtype=torch.long), torch.ones(2, 1))
    u = uniform(run_keys(7, [0, 1], "linear-q"), 0, 5)
    out = q(state)
    assert q.calls == 1
    tie = 0 if u[1, 0] > u[1, 1] else 1
    assert out.get(keys.ACTION).tolist() == [2, tie]
    torch.testing.assert_close(out.get("action_value"), torch.tensor([[0.0, 0.0, 1.0],
                                                                      [1.0, 1.0, 0.0]]))


def test_exploration_draws_a_uniform_action_with_probability_epsilon():
    q = agent(epsilon=1.0, runs=2, actions=3)
    q.W[:, 2, 0] = 1.0
    state = _state(torch.zeros(2, 1, dtype=torch.long), torch.ones(2, 1))
    for step in range(40):
        u = uniform(run_keys(7, [0, 1], "linear-q"), step, 5)
        assert q(state).get(keys.ACTION).tolist() == (u[:, -1] * 3).long().tolist()
    half = agent(epsilon=0.5, runs=2, actions=3)
    half.W[:, 2, 0] = 1.0
    for step in range(40):
        u = uniform(run_keys(7, [0, 1], "linear-q"), step, 5)
        want = torch.where(u[:, -2] < 0.5, (u[:, -1] * 3).long(), 2)
        assert half(state).get(keys.ACTION).tolist() == want.tolist()


@pytest.mark.parametrize("params, task, message", [
    ({"alpha": 0}, "waterworld", "arm A.params.alpha must be a number in (0, 1], got 0"),
    ({"alpha": 1.5}, "waterworld", "arm A.params.alpha must be a number in (0, 1]"),
    ({"gamma": 1}, "waterworld", "arm A.params.gamma must be a number in [0, 1), got 1"),
    ({"gamma": -0.1}, "waterworld", "arm A.params.gamma must be a number in [0, 1)"),
    ({"epsilon": -0.5}, "waterworld", "arm A.params.epsilon must be a number in [0, 1], got -0.5"),
    ({"share_ovc": "yes"}, "waterworld", "arm A.params.share_ovc must be true or false"),
    ({"reward_after_minutes": -1}, "waterworld",
     "arm A.params.reward_after_minutes must be a number >= 0 or null, got -1"),
    ({"lr": 0.1}, "waterworld", "unknown key arm A.params.lr"),
    ({}, "watermaze", "arm A: kind 'linear-q' (its NRES features read the creeps) runs on task "
                      "'waterworld' only"),
])
def test_validate_refuses_naming_the_key_and_value(params, task, message):
    with pytest.raises(ConfigError, match="^" + re.escape(message)):
        linear_q.validate_linear_q(params, "arm A.params" if task == "waterworld" else "arm A",
                                   task)


def test_validate_accepts_the_edges_of_each_range():
    linear_q.validate_linear_q({"alpha": 1, "gamma": 0, "epsilon": 0, "share_ovc": False,
                                "reward_after_minutes": None}, "arm A.params")
    linear_q.validate_linear_q({"epsilon": 1, "reward_after_minutes": 0}, "arm A.params")


def test_kernel_tables_are_the_maps_boxes_resolutions_and_offsets():
    world = WaterWorldConfig(world_size=100.0, num_creeps=2)
    for share in (True, False):
        features = NRESFeatures(world, share)
        pc_lo, pc_span, ovc_lo, ovc_span, res_f, res_i, offsets, blocks = \
            features.kernel_tables()
        pc = features.pc.navigation_map
        np.testing.assert_array_equal(pc_lo, pc.lo.numpy())
        np.testing.assert_array_equal(pc_span, (pc.hi - pc.lo).numpy())
        np.testing.assert_array_equal(ovc_lo, features.ovc.navigation_map.lo.numpy())
        ovc = features.ovc.navigation_map
        np.testing.assert_array_equal(ovc_span, (ovc.hi - ovc.lo).numpy())
        assert res_f.dtype == np.float64 and res_i.dtype == np.int64
        assert res_f.tolist() == res_i.tolist() == [2, 3, 5, 7, 11, 13]
        assert offsets.dtype == np.int64 and offsets.tolist() == [0, 4, 13, 38, 87, 208]
        assert blocks.tolist() == ([0, 377, 377] if share else [0, 377, 754])


def test_saved_runs_keep_their_weights_counter_and_config_and_learn_on():
    from neorl_torch.train.chunks import ChunkRequest

    world = WaterWorldConfig()
    request = ChunkRequest(arm="lq", kind="linear-q", params={"alpha": 0.2, "gamma": 0.5},
                           run_ids=[3, 5], seed=9, minutes=0.5, world=world)
    config = linear_q.saved_config(request)
    assert config["kind"] == "linear-q" and config["arm"] == "lq" and config["seed"] == 9
    assert config["params"] == {"alpha": 0.2, "gamma": 0.5} and config["minutes"] == 0.5
    assert config["world"]["num_creeps"] == world.num_creeps and config["task"] == "waterworld"
    features = NRESFeatures(world, True)
    live = linear_q.LinearQ(features, 2, 0.2, 0.5, 0.0, 9, [3, 5])
    live.W.copy_(torch.arange(2 * 4 * features.num_features, dtype=torch.float32)
                 .view(2, 4, -1) % 7 - 3)
    live.calls = 11
    payloads = linear_q.linear_q_payloads(live, config, [3, 5], 250)
    assert [p["run"] for p in payloads] == [3, 5] and payloads[1]["steps"] == 250
    assert torch.equal(payloads[1]["state"]["W"], live.W[1])
    assert int(payloads[0]["shared"]["calls"]) == 11
    saved = linear_q.SavedLinearQ([{**p, "path": f"run_{p['run']}.pt"} for p in payloads])
    agent = saved.policy
    assert torch.equal(agent.W, live.W) and agent.calls == 11
    assert (agent.alpha, agent.gamma, agent.epsilon) == (0.2, 0.5, 0.05)  # epsilon: the default
    env = linear_q.make_env(request)
    assert env.batch_size == torch.Size([2])
    states = env.reset()
    index, value = features(states)
    for run in (0, 1):
        want = [sum(float(value[run, j]) * float(live.W[run, a, index[run, j]])
                    for j in range(index.shape[1])) for a in range(4)]
        torch.testing.assert_close(saved.values_at(run, states[run : run + 1])[0],
                                   torch.tensor(want))
    batch = env.rollout(3, saved, break_when_any_done=False)  # [R, T]
    before = agent.W.clone()
    saved.learning = False
    saved.learn(batch)
    assert torch.equal(agent.W, before)
    saved.learning = True
    saved.learn(batch)
    assert not torch.equal(agent.W, before)
