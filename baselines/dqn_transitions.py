"""What a DQN run's replay stores: one transition per decision, n-step returns, the capacity.

Shared by the reference loop (:mod:`~neorl_torch.baselines.dqn_reference`), its compiled twin
(:mod:`~neorl_torch.baselines.dqn_lean`) and PPO's rollouts (:func:`decisions`).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase

from neorl_torch import keys
from neorl_torch.baselines.dqn_config import Args
from neorl_torch.train.clock import steps_per_batch, total_steps
from neorl_torch.train.recorder import BATCH_SECONDS


def decisions(data: TensorDictBase, repeat: int, gamma: float) -> TensorDictBase:
    """Per-step transitions [R, T] -> one transition per decision [R, T / repeat].

    A decision's reward is ``sum_i gamma^i r_i`` over the steps it was held, and its next state is
    the state after the last of them; the learner then discounts by ``gamma ** repeat``. Where
    the data carry ``("next", "terminated")`` (the water maze's reaches), a decision terminates if
    any of its steps does, and the rewards of its steps after that are dropped (a new trial).
    """
    if repeat == 1:
        return data
    R, T = data.shape
    reward = data.get((keys.NEXT, keys.REWARD)).reshape(R, T // repeat, repeat)
    discounts = gamma ** torch.arange(repeat, dtype=reward.dtype)
    nxt = data.get(keys.NEXT)[:, repeat - 1 :: repeat].clone(False)
    terminated = data.get((keys.NEXT, keys.TERMINATED), None)
    if terminated is not None:
        terminated = terminated.reshape(R, T // repeat, repeat)
        after = (terminated.cumsum(-1) - terminated.long()) > 0  # steps after a termination
        reward = reward.masked_fill(after, 0.0)
        ended = terminated.any(-1, keepdim=True)
        nxt.set(keys.TERMINATED, ended)
        nxt.set(keys.DONE, ended | nxt.get(keys.DONE))
    out = data[:, ::repeat].exclude(keys.NEXT)
    out.set(keys.NEXT, nxt)
    out.set((keys.NEXT, keys.REWARD), (reward * discounts).sum(-1, keepdim=True))
    return out


def n_step_returns(reward: torch.Tensor, n: int, discount: float,
                   terminated: torch.Tensor | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """n-step returns of consecutive decisions, ``[R, M] -> [R, M - n + 1]`` (Sutton 1988).

    The transition of decision d sums ``discount^j reward[d + j]`` for j = 0 .. n - 1 and ends at
    the next state of decision ``d + n - 1``; where a decision of the window terminates (a reach
    on the water maze), it stops there: no reward after it, and no bootstrap. The learner then
    bootstraps with ``discount^n`` (one discount for every transition that does not terminate).

    Args:
        reward (Tensor [R, M]): each decision's (discounted) reward, in time order.
        n (int): decisions per transition.
        discount (float): a decision's discount, ``gamma ** action_repeat``.
        terminated (BoolTensor [R, M], optional): whether each decision ended its trial.

    Returns:
        (returns [R, M - n + 1], end [R, M - n + 1] (int64: j of the decision ``d + j`` whose
        next state the transition ends at), ended [R, M - n + 1] (bool: it terminates)).
    """
    R, M = reward.shape
    width = M - n + 1
    returns = reward[:, :width].clone()
    end = torch.zeros(R, width, dtype=torch.long)
    ended = torch.zeros(R, width, dtype=torch.bool)
    alive = torch.ones(R, width, dtype=torch.bool)
    if terminated is not None:
        ended = terminated[:, :width].clone()
        alive = ~ended
    for j in range(1, n):  # n is small: a loop over the window, not over runs or steps
        returns += torch.where(alive, discount**j * reward[:, j:j + width], 0.0)
        end = torch.where(alive, j, end)
        if terminated is not None:
            stops = alive & terminated[:, j:j + width]
            ended |= stops
            alive &= ~stops
    return returns, end, ended


def replay_capacity(args: Args, minutes: float, world: Any) -> int:
    """Replay items a run keeps: ``buffer_size``, or fewer when its ``minutes`` decide less.

    No run stores more items than it makes decisions; a saved agent that keeps learning keeps
    as many as its run could (a ring: the oldest go first).
    """
    T = steps_per_batch(BATCH_SECONDS, world.steps_per_second)
    decisions_total = total_steps(minutes, world.steps_per_second, T) // args.action_repeat
    return max(1, min(args.buffer_size, decisions_total))
