"""How R DQN runs act: epsilon-greedy draws per run, the epsilon schedule, frame skip.

Shared by the reference loop (:mod:`~neorl_torch.baselines.dqn_reference`), its compiled twin
(:mod:`~neorl_torch.baselines.dqn_lean`) and saved agents (:mod:`~neorl_torch.baselines.dqn_saved`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from neorl_torch import keys
from neorl_torch.agent.random import run_keys, uniform


class EpsilonGreedy(TensorDictModuleBase):
    """Replace each run's greedy action by a uniform one with probability ``eps``.

    The draws come from a counter-based stream per run, keyed by (seed, run id), so a run explores
    the same way in any chunk (torchrl's EGreedyModule draws from the global generator).
    """

    in_keys = [keys.ACTION]  # noqa: RUF012
    out_keys = [keys.ACTION]  # noqa: RUF012

    def __init__(self, seed: int, run_ids: list[int], num_actions: int = 4) -> None:
        super().__init__()
        self.keys = run_keys(seed, run_ids, "dqn-eps")
        self.num_actions = num_actions
        self.eps = 1.0
        self.calls = 0

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        """Overwrite ``action`` [R] where the run explores."""
        from torchrl.envs.utils import ExplorationType, exploration_type

        if exploration_type() in (ExplorationType.DETERMINISTIC, ExplorationType.MODE):
            return td
        u = uniform(self.keys, self.calls, 2).to(torch.float32)  # [R, 2]
        self.calls += 1
        greedy = td.get(keys.ACTION)
        u = u.to(greedy.device)
        explore = u[:, 0] < self.eps
        random_action = (u[:, 1] * self.num_actions).long().clamp_(max=self.num_actions - 1)
        td.set(keys.ACTION, torch.where(explore, random_action, greedy))
        return td


class ActionRepeat(TensorDictModuleBase):
    """Run ``policy`` every ``repeat`` calls and hold its outputs in between (frame skip).

    Call ``restart()`` after a collector's construction: its probe call must not shift the
    decision steps, which the learner expects at game steps 0, repeat, 2 repeat, ...
    """

    def __init__(self, policy: TensorDictModuleBase, repeat: int) -> None:
        super().__init__()
        self.policy = policy
        self.repeat = repeat
        self.in_keys = list(policy.in_keys)
        self.out_keys = list(policy.out_keys)
        self.calls = 0
        self._held: TensorDictBase | None = None

    def restart(self) -> None:
        """The next call is a decision step."""
        self.calls = 0

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        """Decide on every ``repeat``-th call; otherwise write the held outputs."""
        if self.calls % self.repeat == 0 or self._held is None:
            td = self.policy(td)
            self._held = td.select(*self.out_keys).clone()
        else:
            td.update(self._held)
        self.calls += 1
        return td


def linear_schedule(start: float, end: float, duration: float, t: float) -> float:
    """Linear from ``start`` at t = 0 to ``end`` at t = duration, then constant."""
    if duration <= 0:
        return end
    return start + (end - start) * min(t / duration, 1.0)
