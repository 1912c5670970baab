"""Saved agents as ready torchrl policies: :class:`SavedAgent`, the face every kind fills in.

Each learning kind subclasses it (:class:`~neorl_torch.train.neorl_saved.SavedNeoRL`, the
baselines' ``SavedDQN`` and ``SavedLinearQ``); :func:`neorl_torch.playback.load_agent` reads the
files (:mod:`neorl_torch.train.agent_file`, docs/agent-files.md) and builds the right one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from neorl_torch.train.agent_file import AgentFileError, check_fits, stack_runs


class SavedAgent(TensorDictModuleBase):
    """R saved runs of one arm as one policy for the batched env (``batch_size [R]``).

    Call it on a TensorDict of world states [R] (as a torchrl collector or ``env.rollout``
    does) and it writes ``"action"`` [R], acting as the live agents did at the end of their
    runs (exploration included, from the same random streams).

    Attributes:
        kind (str): ``"neorl"``, ``"dqn"`` or ``"linear-q"``.
        config (dict): the config the files were saved with (:mod:`~.agent_file`).
        run_ids (list[int]): the runs, in batch order.
        steps (int): game steps every run had learned when saved.
        paths (list[str]): the files.
        policy (TensorDictModuleBase): the underlying module.
        can_learn (bool): :meth:`learn` keeps learning (DQN agents act only).
    """

    can_learn = True

    def __init__(self, payloads: list[dict[str, Any]], device: str = "cpu") -> None:
        super().__init__()
        first = payloads[0]
        self.kind = first["config"]["kind"]
        self.config = first["config"]
        self.run_ids = [int(p["run"]) for p in payloads]
        self.steps = int(first["steps"])
        self.paths = [p["path"] for p in payloads]
        self.device = torch.device(device)
        state, shared = self.stack(payloads)
        try:
            self.policy = self.build(state, shared)
        except AgentFileError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, RuntimeError) as error:
            # A config and state that passed their checks and still do not build together.
            cause = str(error).strip().splitlines()[0][:200] if str(error).strip() else ""
            raise AgentFileError(
                f"agent file {self.paths[0]!r} does not fit its config: building its "
                f"{self.kind} agent failed ({type(error).__name__}: {cause})"
            ) from None
        self.in_keys = list(self.policy.in_keys)
        self.out_keys = list(self.policy.out_keys)

    # ------------------------------------------------------------------ per kind
    def stack(self, payloads: list[dict[str, Any]]) -> tuple[dict[str, torch.Tensor],
                                                            dict[str, torch.Tensor]]:
        """The runs' states stacked on a new dim 0, and the shared tensors (each kind may pad)."""
        return stack_runs(payloads)

    def build(self, state: dict[str, torch.Tensor], shared: dict[str, torch.Tensor]) -> Any:
        """Build the policy from ``self.config`` and load the stacked state (each kind)."""
        raise NotImplementedError

    def fit(self, expected: dict[str, torch.Tensor], given: dict[str, torch.Tensor]) -> None:
        """Refuse a state that does not fit what the config builds (names, shapes, dtypes)."""
        check_fits(self.paths[0], expected, given)

    # ------------------------------------------------------------------ the policy
    @property
    def num_runs(self) -> int:
        """R, the runs in the batch."""
        return len(self.run_ids)

    @property
    def task(self) -> str:
        """``"waterworld"`` or ``"watermaze"``."""
        return self.config["task"]

    def world(self) -> Any:
        """The world config the agents learned in (WaterWorldConfig or WaterMazeConfig)."""
        return world_config(self.task, self.config["world"])

    def make_env(self, seed: int) -> Any:
        """R fresh worlds of the agents' task, world r drawn from (seed, run_ids[r])."""
        if self.task == "watermaze":
            from neorl_torch.envs.watermaze import WaterMazeTorchEnv

            return WaterMazeTorchEnv(self.num_runs, self.world(), seed=seed,
                                     world_ids=self.run_ids)
        from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv

        return WaterWorldTorchEnv(self.num_runs, self.world(), seed=seed, world_ids=self.run_ids)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Act on world states [R]."""
        return self.policy(tensordict)

    def learn(self, batch: TensorDictBase) -> None:
        """Learn from a collector batch [R, T] (the kind's own rule; see each kind)."""
        raise NotImplementedError(f"saved {self.kind} agents do not learn")

    def set_desire(self, desire: Sequence[float]) -> None:
        """Replace what neoRL agents desire (green, red); other kinds refuse."""
        raise ValueError(
            f"desire re-values neoRL agents only; a {self.kind} agent learned its values from "
            f"reward and has no desire to change"
        )

    def values_at(self, run: int, states: TensorDictBase) -> torch.Tensor:
        """Run ``run``'s action values [N, A] at N world states (for value maps)."""
        raise NotImplementedError


def world_config(task: str, fields: dict[str, Any]) -> Any:
    """The world config of a task from its fields (as saved: JSON lists become tuples)."""
    if task == "watermaze":
        from neorl_torch.envs.watermaze import WaterMazeConfig

        fields = dict(fields)
        if isinstance(fields.get("platform_position"), list):
            fields["platform_position"] = tuple(fields["platform_position"])
        return WaterMazeConfig(**fields)
    from neorl_torch.envs.config import WaterWorldConfig

    return WaterWorldConfig(**fields)
