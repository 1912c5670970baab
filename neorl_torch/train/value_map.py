"""Value maps: the agent's desire-weighted value over the arena, for one snapshot of a world."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase

from neorl_torch import keys
from neorl_torch.agent.policy import NeoRLAgent


@torch.no_grad()
def value_map(
    agent: NeoRLAgent,
    state: TensorDictBase,
    world_size: float,
    run: int = 0,
    grid: int = 40,
    observe: Callable[[torch.Tensor], dict[str, torch.Tensor]] | None = None,
) -> torch.Tensor:
    """``max_a Q(a)`` with the agent placed at each cell centre of a grid, the rest as in ``state``.

    Q is the behaviour's action value: the desire-weighted sum of OVFs over modalities, streams,
    resolutions and tiles, with run ``run``'s weights and the desire the agent acts on
    (:meth:`NeoRLAgent.desire`): the elements' desire for an element modality, the learned
    anticipated reward (times the desire for reward) for an anticipated one. Where the agent's
    modalities read its velocity, it is placed at rest.

    Args:
        agent: the agents.
        state: world states [R] (the env's keys).
        world_size (float): W (px); the grid covers ``[0, W]^2``.
        run (int): which run to map.
        grid (int): cells per axis.
        observe (callable, optional): ``observe(points [G^2, 2]) -> {key: tensor [G^2, ...]}``,
            what the agent would observe at each point for keys that depend on its position
            (e.g. a latent modality's pixels); those keys replace the snapshot's.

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
    observed = observe(points) if observe is not None else {}
    placed = TensorDict(
        {
            key: snapshot.get(key).expand(G2, *snapshot.get(key).shape)
            for key in agent.in_keys
            if key != keys.AGENT_POSITION and key not in observed
        },
        batch_size=[G2],
    )
    placed.set(keys.AGENT_POSITION, points)
    if keys.AGENT_VELOCITY in placed.keys():
        placed.set(keys.AGENT_VELOCITY, torch.zeros(G2, 2))
    for key, value in observed.items():
        placed.set(key, value)
    total = torch.zeros(G2, agent.num_actions)
    for m in agent.modalities:
        layer = agent.layers[m.name]
        tiles, desire = agent.desire(m, state)  # [R, S, D], as the agent acts
        S = tiles.shape[1]
        dense = torch.zeros(S, layer.num_ovfs).scatter_add_(-1, tiles[run], desire[run].float())
        phi = m.features(placed)  # [G^2, S, n]
        q = layer.values_of_run(run, phi.reshape(G2 * S, -1)).view(G2, S, agent.num_actions, -1)
        total += torch.einsum("psak,sk->pa", q, dense)
    return total.amax(dim=-1).view(grid, grid)
