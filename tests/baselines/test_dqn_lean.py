"""The DQN baseline's lean loop: the networks, gradients and algorithm of torchrl's pipeline."""

import numpy as np
import pytest
import torch
from test_dqn_step import _frames, _inputs  # the engine's observations and the lean inputs

from neorl_torch.baselines.dqn import LeanQ, QNetwork, run
from neorl_torch.envs import WaterWorldConfig
from neorl_torch.train.chunks import ChunkRequest

WORLD = WaterWorldConfig()


@pytest.mark.parametrize("observation", ["nres", "vector"])
def test_lean_networks_compute_the_modules_action_values(observation):
    net = QNetwork(observation, 16, 2, WORLD, [0, 1, 2], seed=1)
    obs = _frames(steps=40, seed=0)[-8:]  # [N=8, R=3, D]
    expected = net(obs).transpose(0, 1)  # [R, N, A]
    lean = LeanQ(net)
    got = lean.forward(lean.parameters(), _inputs(net, obs.transpose(0, 1).contiguous()))
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("params", [{"observation": "nres", "first_layer": "exact"},
                                    {"observation": "nres", "first_layer": "lazy"},
                                    {"observation": "vector"}])
def test_lean_and_torchrl_loops_learn_alike(params):
    # Same algorithm, same random streams: over a short chunk with learning the two loops take
    # mostly the same actions (float32 rounding of different kernels lets them drift apart).
    request = dict(arm="DQN", kind="dqn", run_ids=[0, 1], seed=3, minutes=0.3, world=WORLD,
                   params={**params, "hidden": 16, "learning_starts": 200})
    lean = run(ChunkRequest(**request))
    reference = run(ChunkRequest(**request), lean=False)
    assert lean.rewards.shape == reference.rewards.shape
    # Exploration is near 1 this early, so the catches follow the same draws.
    difference = np.abs(lean.rewards - reference.rewards).sum()
    assert difference <= 0.2 * np.abs(reference.rewards).sum() + 4
    again = run(ChunkRequest(**request))
    assert again.rewards.tobytes() == lean.rewards.tobytes()  # deterministic
