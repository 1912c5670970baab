"""Value maps: the agent's desire-weighted value over the arena, for one snapshot of a world."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from neorl_torch import keys
from neorl_torch.agent.policy import NeoRLAgent


@torch.no_grad()
def value_map(
    agent: NeoRLAgent, state: TensorDictBase, world_size: float, run: int = 0, grid: int = 40
) -> torch.Tensor:
    """``max_a Q(a)`` with the agent placed at each cell centre of a grid, creeps as in ``state``.

    Q is the behaviour's action value: the desire-weighted sum of OVFs over modalities, streams,
    resolutions and tiles, with run ``run``'s weights and desire.

    Args:
        agent: the agents.
        state: world states [R] (the env's keys).
        world_size (float): W (px); the grid covers ``[0, W]^2``.
        run (int): which run to map.
        grid (int): cells per axis.

    Returns:
        Tensor, [grid, grid] float32, rows are y (top to bottom), columns x.
    """
    if not 0 <= run < agent.num_runs:
        raise ValueError(f"run must be in [0, {agent.num_runs}), got run={run!r}")
    centres = (torch.arange(grid, dtype=torch.float32) + 0.5) * (world_size / grid)
    gy, gx = torch.meshgrid(centres, centres, indexing="ij")
    points = torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1)  # [G^2, 2]
    G2 = points.shape[0]
    snapshot = state[run]
    placed = TensorDict(
        {
            key: snapshot.get(key).expand(G2, *snapshot.get(key).shape)
            for key in agent.in_keys
            if key != keys.AGENT_POSITION
        },
        batch_size=[G2],
    )
    placed.set(keys.AGENT_POSITION, points)
    total = torch.zeros(G2, agent.num_actions)
    one_run = state[run : run + 1]
    for m in agent.modalities:
        layer = agent.layers[m.name]
        tiles, desire = m.desire(one_run, agent.desire_by_kind[run : run + 1])  # [1, S, D]
        S = tiles.shape[1]
        dense = torch.zeros(S, layer.num_ovfs).scatter_add_(-1, tiles[0], desire[0].float())
        phi = m.features(placed)  # [G^2, S, n]
        q = layer.values_of_run(run, phi.reshape(G2 * S, -1)).view(G2, S, agent.num_actions, -1)
        total += torch.einsum("psak,sk->pa", q, dense)
    return total.amax(dim=-1).view(grid, grid)
