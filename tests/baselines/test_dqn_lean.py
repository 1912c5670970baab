"""The DQN baseline's lean loop: the networks, gradients and algorithm of torchrl's pipeline."""

import numpy as np
import pytest
import torch

from neorl_torch.baselines.dqn import LeanQ, QNetwork, run
from neorl_torch.envs import WaterWorldConfig, WaterWorldEngine
from neorl_torch.train.chunks import ChunkRequest

WORLD = WaterWorldConfig()


def _observations(num_worlds, steps=40, seed=0):
    engine = WaterWorldEngine(WORLD, num_worlds, seed=seed)
    engine.reset()
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(steps):
        engine.step(rng.integers(0, 4, num_worlds))
        frames.append(engine.observation())
    return torch.from_numpy(np.stack(frames[-8:]))  # [N=8, R, D]


def _lean_inputs(net, obs):
    from neorl_torch.train import _lean_kernels

    qin = net.input
    if qin.observation == "vector":
        return obs.transpose(0, 1) * qin.scale
    pc, ovc = qin.nres.pc.navigation_map, qin.nres.ovc.navigation_map
    flat = obs.transpose(0, 1).reshape(-1, obs.shape[-1]).numpy()
    n = (1 + WORLD.num_creeps) * pc.num_resolutions
    index, value = np.empty((flat.shape[0], n), np.int64), np.empty((flat.shape[0], n), np.float32)
    res = np.array(pc.resolutions, dtype=np.float64)
    _lean_kernels.nres_sparse(flat, WORLD.num_creeps, pc.lo.numpy(), pc._span.numpy(),
                              ovc.lo.numpy(), ovc._span.numpy(), res, res.astype(np.int64),
                              pc.offsets.numpy(), qin.nres.features_per_stream, index, value)
    shape = (obs.shape[1], obs.shape[0], n)
    return torch.from_numpy(index).view(shape), torch.from_numpy(value).view(shape)


@pytest.mark.parametrize("observation", ["nres", "vector"])
def test_lean_networks_compute_the_modules_action_values(observation):
    net = QNetwork(observation, 16, 2, WORLD, [0, 1, 2], seed=1)
    obs = _observations(3)
    expected = net(obs).transpose(0, 1)  # [R, N, A]
    lean = LeanQ(net)
    got = lean.forward(lean.parameters(), _lean_inputs(net, obs))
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
