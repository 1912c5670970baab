"""Bad inputs to the agent and the OVF layer: no public call reaches memory it does not own, and
bad inputs are refused naming them."""

from __future__ import annotations

import copy
import re

import pytest
import torch

from neorl_torch import keys
from neorl_torch.agent.ovf import numba_available
from neorl_torch.agent.policy import NeoRLAgent
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.nres.modalities import ObjectVectorCells, PlaceCells

BACKENDS = [
    "torch",
    pytest.param(
        "numba", marks=pytest.mark.skipif(not numba_available(), reason="numba is not installed")
    ),
]


_MADE: dict[str, tuple[NeoRLAgent, object]] = {}


def _agent_and_batch(backend: str):
    """A copy of one agent per backend that has learned once, and the batch it learned from."""
    if backend not in _MADE:
        env = WaterWorldTorchEnv(2, seed=0)
        agent = NeoRLAgent([PlaceCells(250.0), ObjectVectorCells(250.0, 3)], num_runs=2, seed=0,
                           backend=backend)
        batch = env.rollout(6, agent, break_when_any_done=False)
        agent.learn(batch)  # some weights are non-zero, so a stray update would show
        _MADE[backend] = agent, batch
    agent, batch = _MADE[backend]
    return copy.deepcopy(agent), batch.clone()


def _weights(agent: NeoRLAgent) -> dict[str, torch.Tensor]:
    return {name: layer.weights.clone() for name, layer in agent.layers.items()}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("bad", [4, 7, -1, 10**6, 10**8])
def test_learn_refuses_an_action_outside_0_to_3_and_changes_no_weight(backend, bad):
    agent, batch = _agent_and_batch(backend)
    before = _weights(agent)
    batch[keys.ACTION][1, 3] = bad
    with pytest.raises(ValueError, match=re.escape(
            f"actions must be actions in 0..3, got {bad} at index [1, 3]")):
        agent.learn(batch)
    for name, w in _weights(agent).items():
        assert torch.equal(w, before[name]), name


@pytest.mark.parametrize("backend", BACKENDS)
def test_learn_refuses_features_outside_their_block(backend):
    agent, batch = _agent_and_batch(backend)
    before = _weights(agent)
    phi = batch[("features", "pc")]
    phi[0, 2, 0, 1] = -5
    with pytest.raises(ValueError, match=re.escape("phi holds feature -5 at index [0, 2, 0, 1]")):
        agent.learn(batch)
    phi[0, 2, 0, 1] = 10**9
    with pytest.raises(ValueError, match=re.escape("phi holds feature 1000000000")):
        agent.learn(batch)
    for name, w in _weights(agent).items():
        assert torch.equal(w, before[name]), name


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_layer_refuses_bad_indices_in_every_public_call(backend):
    agent, _ = _agent_and_batch(backend)
    layer = agent.layers["pc"]
    n = layer.num_slots
    good = layer._feature_low.expand(2, 1, n).clone()
    bad = good.clone()
    bad[1, 0, n - 1] = layer._feature_high[n - 1]
    with pytest.raises(ValueError, match="phi holds feature"):
        layer.values(bad)
    with pytest.raises(ValueError, match="phi holds feature"):
        layer.values_of_run(0, bad[1])
    with pytest.raises(ValueError, match=re.escape("run must be in 0..1, got run=2")):
        layer.values_of_run(2, good[0])
    tiles = torch.zeros(2, 1, 1, dtype=torch.long)
    desire = torch.ones(2, 1, 1)
    layer.action_values(good, tiles, desire)
    with pytest.raises(ValueError, match="phi holds feature"):
        layer.action_values(bad, tiles, desire)
    with pytest.raises(ValueError, match=re.escape(
            f"tiles must be OVF indices (tiles) in 0..{layer.num_ovfs - 1}, got -1")):
        layer.action_values(good, tiles - 1, desire)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seed": -1}, "seed must be a non-negative integer, got seed=-1"),
        ({"seed": 1.5}, "seed must be a non-negative integer, got seed=1.5"),
        ({"seed": True}, "seed must be a non-negative integer, got seed=True"),
        ({"run_ids": [0, 0]}, "run_ids must be 2 distinct non-negative integers, got [0, 0]"),
        ({"run_ids": [-1, 2]}, "run_ids must be 2 distinct non-negative integers"),
    ],
)
def test_agent_arguments_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        NeoRLAgent([PlaceCells(250.0)], num_runs=2, **kwargs)


@pytest.mark.parametrize("desire", ["ab", None, [[1, 2], [3]], {"green": 1}])
def test_set_desire_refuses_what_is_not_numbers(desire):
    agent = NeoRLAgent([PlaceCells(250.0)], num_runs=2)
    with pytest.raises(ValueError, match=re.escape("desire must be")):
        agent.set_desire(desire)


def test_learn_needs_transitions_and_act_needs_the_agents_batch():
    agent, batch = _agent_and_batch("torch")
    with pytest.raises(ValueError, match=re.escape("learn needs a batch of transitions with "
                                                   "['next']")):
        agent.learn(batch.exclude("next"))
    env = WaterWorldTorchEnv(3, seed=0)  # an agent for R=2 on an env of B=3
    with pytest.raises(ValueError, match=re.escape(
            "the agent holds R=2 runs and acts on world states [R], got batch_size (3,)")):
        env.rollout(2, agent)


def test_place_cells_sized_for_another_world_are_refused():
    env = WaterWorldTorchEnv(2, seed=0, world_size=500.0)
    agent = NeoRLAgent([PlaceCells(250.0)], num_runs=2, seed=0)
    with pytest.raises(ValueError, match=re.escape("outside the place cells' map [0, 250]^2")):
        env.rollout(400, agent, break_when_any_done=False)


def test_the_trainer_refuses_modalities_sized_for_another_world():
    from neorl_torch.train.config import TrainConfig
    from neorl_torch.train.trainer import NeoRLTrainer

    config = TrainConfig(runs=2, minutes=0.01, env={"world_size": 500.0})
    agent = NeoRLAgent([PlaceCells(250.0), ObjectVectorCells(250.0, 3)], num_runs=2)
    with pytest.raises(ValueError, match=re.escape(
            "modality 'pc' is sized for a world of 250 px, the env's world is 500 px")):
        NeoRLTrainer(config, None, agent=agent, tensorboard=False, progress=False)
    with pytest.raises(ValueError, match=re.escape("config must be a TrainConfig")):
        NeoRLTrainer({"runs": 2}, None)
