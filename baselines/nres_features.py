"""The NRES one-hot input of the baselines that read what neoRL reads (linear Q, DQN ``nres``).

The features are those of the neoRL PC+OVC agent: the multi-resolution place-cell map of the
agent's position (377 one-hot features, 6 active) and, for each creep, the multi-resolution
object-vector map of agent - creep (377 per block, 6 active). An OVC block is signed by its
creep's anticipated reward (+1 green, -1 red): the neoRL agent weights each OVC stream by that
reward (its desire); without it nothing in the input tells green from red. Built from
:mod:`neorl_torch.nres.modalities` feature indices. This is the reference; its compiled twin, the
one definition every lean loop calls, is ``_nres_active`` of
:mod:`~neorl_torch.baselines._lean_arm_kernels` (:meth:`NRESFeatures.kernel_tables` gives it the
maps).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from neorl_torch import keys
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.engine import KIND_GREEN
from neorl_torch.nres.modalities import ObjectVectorCells, PlaceCells


class NRESFeatures:
    """World states -> active NRES features and their values, ``[..., n]`` each.

    n = (1 + C) x 6: per stream (PC, then one OVC stream per creep slot) one feature per
    resolution of the multi-resolution map.

    Args:
        world (WaterWorldConfig): the world (size, creeps).
        share_ovc (bool): one OVC block for all creeps (F = 2 x 377) or one per creep slot
            (F = (1 + C) x 377).

    Attributes:
        num_features (int): F, the input width.
        features_per_stream (int): 377, the features of one block.
    """

    def __init__(self, world: WaterWorldConfig, share_ovc: bool) -> None:
        self.pc = PlaceCells(world.world_size)
        self.ovc = ObjectVectorCells(world.world_size, world.num_creeps)
        self.features_per_stream = F = self.pc.navigation_map.num_features  # 377
        assert self.ovc.navigation_map.num_features == F
        self.num_creeps = C = world.num_creeps
        # First feature of each stream's block: PC, then the OVC block of each creep slot.
        blocks = [0] + ([F] * C if share_ovc else [F * (1 + c) for c in range(C)])
        self.offsets = torch.tensor(blocks).unsqueeze(-1)  # [1 + C, 1]
        self.num_features = F * (2 if share_ovc else 1 + C)

    @property
    def num_active(self) -> int:
        """N = (1 + C) x M, the active features of a state (M resolutions)."""
        return (1 + self.num_creeps) * self.pc.navigation_map.num_resolutions

    def kernel_tables(self) -> tuple[Any, ...]:
        """The maps' boxes, resolutions and each stream's block, as the compiled twin reads them.

        ``(pc_lo, pc_span, ovc_lo, ovc_span, n, stride, offsets, blocks)``: the arguments of
        :func:`~neorl_torch.baselines._lean_arm_kernels.nres_features` and
        :func:`~neorl_torch.baselines._lean_arm_kernels.nres_sparse` after the states.
        """
        import numpy as np

        pc, ovc = self.pc.navigation_map, self.ovc.navigation_map
        assert pc.resolutions == ovc.resolutions
        return (pc.lo.numpy(), pc._span.numpy(), ovc.lo.numpy(), ovc._span.numpy(),
                np.array(pc.resolutions, dtype=np.float64),
                np.array(pc.resolutions, dtype=np.int64), pc.offsets.numpy().astype(np.int64),
                self.offsets.reshape(-1).numpy().copy())

    def __call__(self, state: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """Active features (LongTensor) and values (+1 PC, +-1 OVC by kind), [..., (1+C) x 6].

        Reads ``agent_position``, ``creep_position`` and ``creep_kind``.
        """
        kind_sign = torch.where(state.get(keys.CREEP_KIND) == KIND_GREEN, 1.0, -1.0)  # [.., C]
        return self._active(state, kind_sign)

    def from_observation(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The same from WaterWorld's flat observation [..., 4 + 5C] (kind column +1 / -1)."""
        creeps = obs[..., 4:].unflatten(-1, (self.num_creeps, 5))  # [..., C, 5]: x, y, vx, vy, kind
        state = TensorDict(
            {keys.AGENT_POSITION: obs[..., 0:2], keys.CREEP_POSITION: creeps[..., 0:2]},
            batch_size=obs.shape[:-1],
        )
        return self._active(state, creeps[..., 4])

    def _active(self, state: TensorDictBase, kind_sign: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        phi = torch.cat([self.pc.features(state), self.ovc.features(state)], dim=-2)  # [.., 1+C, 6]
        phi = phi + self.offsets
        sign = torch.cat([torch.ones_like(kind_sign[..., :1]), kind_sign], dim=-1)  # [.., 1+C]
        return phi.flatten(-2), sign.unsqueeze(-1).expand(phi.shape).flatten(-2)
