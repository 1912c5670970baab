"""What every batched task env offers a trainer: B worlds, their state for checkpoints, their clock.

:class:`BatchedTaskEnv` is the torchrl ``EnvBase`` that WaterWorld's and the water maze's torchrl
faces share. It holds B independent worlds in one numpy *core* (a
:class:`~neorl_torch.envs.engine.WaterWorldEngine` or a
:class:`~neorl_torch.envs.watermaze.WaterMaze`) and implements, once for both:

- ``world_state()`` / ``load_world_state(state)``: the core's state dict, for exact checkpoints
  (after a load, the next full ``reset()`` hands out the restored worlds instead of fresh ones,
  so a collector resumes exactly);
- resets (all worlds, or those of a ``_reset`` mask), seeding and rendering.

``config.steps_per_second`` is the task's clock and ``task`` its name. A subclass sets ``config``
and its core
(:meth:`_core`), declares its specs, and writes ``_step`` and ``_reset_state``.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase


class WorldCore(Protocol):
    """The numpy core of a batched task: B worlds with resets, seeds, state dicts and frames."""

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start the worlds of ``mask`` (all when None) afresh."""

    def seed(self, seed: Any) -> None:
        """Reseed every world."""

    def state_dict(self) -> dict:
        """Everything that determines the worlds' future."""

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""

    def render(self, world: int = 0) -> np.ndarray:
        """An RGB frame of one world."""


class TaskConfig(Protocol):
    """What a trainer reads of a task's config: its clock."""

    steps_per_second: int


class BatchedTaskEnv(EnvBase):
    """B independent worlds of a task as one torchrl env with ``batch_size=[B]``.

    The type a trainer takes (``NeoRLTrainer(env=...)``): besides torchrl's env interface it
    offers ``config.steps_per_second``, :meth:`world_state` and :meth:`load_world_state`.
    """

    config: TaskConfig
    #: The task's name, as studies call it (``"waterworld"``, ``"watermaze"``).
    task: str = ""
    #: Set by :meth:`load_world_state`: the next full reset keeps the restored worlds.
    _resume_pending: bool = False

    def _core(self) -> WorldCore:
        """The numpy core holding the B worlds."""
        raise NotImplementedError

    def _reset_state(self) -> dict[str, Any]:
        """The observation keys (with ``done`` and ``terminated``) right after a reset."""
        raise NotImplementedError

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(-1).cpu().numpy()
        if self._resume_pending and mask is None:
            self._resume_pending = False  # a restored world state stands in for the reset
        else:
            self._core().reset(mask)
        return TensorDict._new_unsafe(self._reset_state(), batch_size=self.batch_size,
                                      device=self.device)

    def world_state(self) -> dict:
        """The worlds' state (bodies, random streams, clocks), for checkpoints."""
        return self._core().state_dict()

    def load_world_state(self, state: dict) -> None:
        """Restore :meth:`world_state`.

        The next full ``reset()`` (a collector's first) then hands out the restored worlds instead
        of fresh ones, so collection resumes exactly.
        """
        self._core().load_state_dict(state)
        self._resume_pending = True

    def _set_seed(self, seed: int | None) -> None:
        self._core().seed(seed)

    def render(self, world: int = 0) -> np.ndarray:
        """An RGB frame of world ``world``, [W, W, 3] uint8 (the maze shows its platform)."""
        return self._core().render(world)

