"""Value maps show the value the agent acts on, for element desire and for learned desire."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from neorl_torch import keys
from neorl_torch.agent.policy import NeoRLAgent
from neorl_torch.envs.watermaze import PIXELS, WaterMazeConfig, WaterMazeTorchEnv
from neorl_torch.nres.modalities import PlaceCells
from neorl_torch.train.value_map import value_map

W = 250.0


def _placed(state: TensorDict, run: int, point: torch.Tensor) -> TensorDict:
    """All runs' states with run ``run``'s agent at ``point``, at rest."""
    placed = state.clone()
    placed.get(keys.AGENT_POSITION)[run] = point
    placed.get(keys.AGENT_VELOCITY)[run] = 0.0
    return placed


def test_value_map_of_learned_desire_is_the_value_the_agent_acts_on():
    torch.manual_seed(0)
    env = WaterMazeTorchEnv(2, WaterMazeConfig(), seed=1)
    state = env.reset()
    pc = PlaceCells(W, resolutions=(2, 5), desire_source="anticipated", velocity_tiles=3)
    agent = NeoRLAgent([pc], num_runs=2, desire=(1.0, 0.0), backend="torch")
    agent.layers["pc"].weights.uniform_(0.0, 1.0)
    # A learned anticipated reward: tile 7 (N5) paid off twice in three arrivals, run 1 only.
    agent.reward_sum_pc[1, 4 + 7] = 2.0
    agent.reward_count_pc[1, 4 + 7] = 3.0
    agent.reward_sum_pc[1, 0] = 1.0
    agent.reward_count_pc[1, 0] = 4.0
    grid = 5
    values = value_map(agent, state, W, run=1, grid=grid)
    centres = (torch.arange(grid, dtype=torch.float32) + 0.5) * (W / grid)
    for iy in range(grid):
        for ix in range(grid):
            point = torch.stack([centres[ix], centres[iy]])
            expected = agent.action_values(_placed(state, 1, point))[1].amax()
            torch.testing.assert_close(values[iy, ix], expected)
    # Run 0 learned no reward: its map is flat zero, whatever its OVFs.
    assert torch.equal(value_map(agent, state, W, run=0, grid=grid), torch.zeros(grid, grid))


def test_value_map_observes_the_pixels_at_each_point_for_a_pixel_modality():
    env = WaterMazeTorchEnv(1, WaterMazeConfig(), seed=1)
    points = torch.tensor([[30.0, 30.0], [200.0, 120.0]])
    seen = env.observe_at(points)[PIXELS]
    assert seen.shape == (2, 1, 32, 32)
    # The agent is a dark disc where it was placed, nowhere else.
    assert seen[0, 0, 3, 3] < 0.2 and seen[1, 0, 3, 3] > 0.9
    assert seen[1, 0, 15, 25] < 0.2
