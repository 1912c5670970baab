"""The torchrl face of WaterWorld: a batched ``EnvBase`` holding B independent worlds."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from neorl_torch import keys
from neorl_torch.envs.base import BatchedTaskEnv
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.engine import NUM_ACTIONS, StepEvents, WaterWorldEngine
from neorl_torch.envs.waterworld import _make_config


class WaterWorldTorchEnv(BatchedTaskEnv):
    """B independent WaterWorlds as one torchrl env with ``batch_size=[B]``.

    The same engine as the Gymnasium faces, so the same seed gives the same worlds. Besides the
    flat ``observation`` (layout as in :class:`~neorl_torch.envs.WaterWorldEnv`) every step
    carries the structured state and the step's events under the keys of :mod:`neorl_torch.keys`:

    | key                | shape       | dtype   | meaning                                       |
    |--------------------|-------------|---------|-----------------------------------------------|
    | observation        | [B, 4 + 5C] | float32 | flat observation                              |
    | agent_position     | [B, 2]      | float32 | agent centre (px)                             |
    | agent_velocity     | [B, 2]      | float32 | agent velocity (px/s)                         |
    | creep_position     | [B, C, 2]   | float32 | creep centres (px)                            |
    | creep_velocity     | [B, C, 2]   | float32 | creep velocities (px/s)                       |
    | creep_kind         | [B, C]      | int64   | 0 green, 1 red                                |
    | caught             | [B, C]      | bool    | creep slot caught in the step                 |
    | contact_position   | [B, C, 2]   | float32 | creep centres at the catch test (pre-respawn) |
    | contact_kind       | [B, C]      | int64   | creep kinds at the catch test                 |
    | board_reset        | [B]         | bool    | no green was left, the board was reset        |
    | reward             | [B, 1]      | float32 | +1 per green, -1 per red caught               |

    The task is continuing: ``done`` and ``terminated`` are always False, so a collector never
    resets it; add a ``StepCounter`` transform for a time limit.

    Args:
        num_worlds (int): B.
        config (WaterWorldConfig, optional): parameters; or pass its fields as keywords.
        seed (int, optional): seed; world b draws from (seed, world_ids[b]).
        world_ids (sequence of int, optional): world ids, default ``0..B-1``.
        device: torch device of the output tensors (the physics runs on the CPU).
    """

    task = "waterworld"

    def __init__(
        self,
        num_worlds: int = 1,
        config: WaterWorldConfig | None = None,
        seed: int | None = None,
        world_ids: Any = None,
        device: str | torch.device = "cpu",
        implementation: str | None = None,
        **params: Any,
    ) -> None:
        self.config = _make_config(config, params)
        self.engine = WaterWorldEngine(self.config, num_worlds, seed=seed, world_ids=world_ids,
                                       implementation=implementation)
        super().__init__(device=device, batch_size=torch.Size([num_worlds]))
        self._make_specs()

    def _make_specs(self) -> None:
        cfg, B, C = self.config, self.engine.num_worlds, self.config.num_creeps
        r, W = cfg.radius, cfg.world_size
        v_agent, v_creep = cfg.max_agent_speed, cfg.creep_max_speed
        low = torch.tensor([r, r, -v_agent, -v_agent] + [r, r, -v_creep, -v_creep, -1.0] * C)
        high = torch.tensor(
            [W - r, W - r, v_agent, v_agent] + [W - r, W - r, v_creep, v_creep, 1.0] * C
        )

        def box(lo: float, hi: float, *shape: int) -> Bounded:
            return Bounded(lo, hi, shape=(B, *shape), dtype=torch.float32, device=self.device)

        self.observation_spec = Composite(
            {
                keys.OBSERVATION: Bounded(
                    low.expand(B, -1).float(), high.expand(B, -1).float(),
                    shape=(B, cfg.observation_size), dtype=torch.float32, device=self.device,
                ),
                keys.AGENT_POSITION: box(r, W - r, 2),
                keys.AGENT_VELOCITY: box(-v_agent, v_agent, 2),
                keys.CREEP_POSITION: box(r, W - r, C, 2),
                keys.CREEP_VELOCITY: box(-v_creep, v_creep, C, 2),
                keys.CREEP_KIND: Categorical(
                    2, shape=(B, C), dtype=torch.int64, device=self.device
                ),
                keys.CAUGHT: Categorical(2, shape=(B, C), dtype=torch.bool, device=self.device),
                keys.CONTACT_POSITION: box(r, W - r, C, 2),
                keys.CONTACT_KIND: Categorical(
                    2, shape=(B, C), dtype=torch.int64, device=self.device
                ),
                keys.BOARD_RESET: Categorical(
                    2, shape=(B,), dtype=torch.bool, device=self.device
                ),
            },
            shape=(B,),
            device=self.device,
        )
        self.action_spec = Categorical(
            NUM_ACTIONS, shape=(B,), dtype=torch.int64, device=self.device
        )
        self.reward_spec = Unbounded(shape=(B, 1), dtype=torch.float32, device=self.device)

    def _state(self, events: StepEvents | None) -> dict[str, torch.Tensor]:
        """The observation keys as tensors; float fields are views of one float32 buffer."""
        eng, B, C = self.engine, self.engine.num_worlds, self.config.num_creeps
        obs = torch.from_numpy(eng.observation())
        per_creep = obs[:, 4:].view(B, C, 5)
        if events is None:
            caught = torch.zeros(B, C, dtype=torch.bool)
            contact_position = per_creep[..., 0:2]
            contact_kind = torch.from_numpy(eng.creep_kind)
            board_reset = torch.zeros(B, dtype=torch.bool)
        else:
            caught = torch.from_numpy(events.caught)
            contact_position = torch.from_numpy(events.contact_position.astype(np.float32))
            contact_kind = torch.from_numpy(events.contact_kind)
            board_reset = torch.from_numpy(events.board_reset)
        state = {
            keys.OBSERVATION: obs,
            keys.AGENT_POSITION: obs[:, 0:2],
            keys.AGENT_VELOCITY: obs[:, 2:4],
            keys.CREEP_POSITION: per_creep[..., 0:2],
            keys.CREEP_VELOCITY: per_creep[..., 2:4],
            keys.CREEP_KIND: torch.from_numpy(eng.creep_kind),
            keys.CAUGHT: caught,
            keys.CONTACT_POSITION: contact_position,
            keys.CONTACT_KIND: contact_kind,
            keys.BOARD_RESET: board_reset,
        }
        if self.device.type != "cpu":
            state = {k: v.to(self.device, non_blocking=True) for k, v in state.items()}
        return state

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(keys.ACTION)
        events = self.engine.step(action.detach().cpu().numpy())
        state = self._state(events)
        state[keys.REWARD] = torch.from_numpy(events.reward.astype(np.float32)).unsqueeze(-1)
        state[keys.DONE] = torch.zeros(self.batch_size[0], 1, dtype=torch.bool, device=self.device)
        state[keys.TERMINATED] = state[keys.DONE].clone()
        return TensorDict._new_unsafe(state, batch_size=self.batch_size, device=self.device)

    def _core(self) -> WaterWorldEngine:
        return self.engine

    def _reset_state(self) -> dict[str, torch.Tensor]:
        state = self._state(None)
        state[keys.DONE] = torch.zeros(self.batch_size[0], 1, dtype=torch.bool, device=self.device)
        state[keys.TERMINATED] = state[keys.DONE].clone()
        return state
