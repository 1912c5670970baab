"""Prioritized replay for R independent DQN runs: per-run priorities over a shared ``[n, R]`` ring.

Proportional prioritization (Schaul, Quan, Antonoglou and Silver, "Prioritized experience
replay", ICLR 2016, section 3.3 and algorithm 1): run r samples its stored transition i with
probability

    P_r(i) = p_r(i)^alpha / sum_k p_r(k)^alpha,     p_r(i) = |TD error of i| + PRIORITY_EPS,

a new transition getting the largest priority the run has seen (so it is sampled soon), and its
loss is weighted by the importance-sampling weight ``w_r(i) = (n P_r(i))^-beta / max_k w_r(k)
= (P_min,r / P_r(i))^beta``, in (0, 1]. beta is annealed from its start to 1 by the caller.

The replay holds one item per decision of all R runs (``[n, R]``), but each run samples its own
indices from its own priorities with its own counter-based uniforms (``run_keys(seed, run id,
"dqn-per")``): run r samples the same way in any chunk. torchrl's ``PrioritizedSampler`` keeps
one priority per item and draws from the global generator, so over this storage it would give all
runs one index set and one priority per item: not R independent learners. The sampling here is
inverse-CDF over each run's cumulative priorities (float64), batched over the runs: O(n) per
gradient step and run, which the reference loop can afford (a sum-tree would make it O(log n)).
"""

from __future__ import annotations

import torch

from neorl_torch.agent.random import run_keys, uniform

#: Added to |TD error| so that no transition's probability is 0 (Schaul et al.'s epsilon).
PRIORITY_EPS = 1e-6


class RunPriorities:
    """Priorities ``p^alpha`` of the items [capacity, R] of a replay ring, one column per run.

    Args:
        capacity (int): items the ring keeps.
        seed (int): the arm's seed; run_ids (list[int]): the runs, in batch order.
        alpha (float): how much the priorities count (0: uniform).

    Attributes:
        weighted (Tensor [capacity, R] float64): ``p^alpha`` of each stored item (0 where empty).
        max_priority (Tensor [R] float64): the largest p each run has seen (1 at the start).
    """

    def __init__(self, capacity: int, seed: int, run_ids: list[int], alpha: float) -> None:
        R = len(run_ids)
        self.alpha = alpha
        self.keys = run_keys(seed, run_ids, "dqn-per")
        self.weighted = torch.zeros(capacity, R, dtype=torch.float64)
        self.max_priority = torch.ones(R, dtype=torch.float64)

    def added(self, positions: torch.Tensor) -> None:
        """Items just written at ring ``positions`` [M] get each run's largest priority yet."""
        self.weighted[positions] = self.max_priority.pow(self.alpha)

    def sample(self, stored: int, batch_size: int, call: int, beta: float
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Each run's minibatch of its first ``stored`` items.

        Args:
            stored (int): items in the ring (positions 0 .. stored - 1).
            batch_size (int): N, samples per run.
            call (int): the draw's counter (the gradient step): fresh uniforms for each.
            beta (float): the importance-sampling exponent.

        Returns:
            (index [N, R] int64, probability [N, R] float64, weight [N, R] float32 in (0, 1]).
        """
        weighted = self.weighted[:stored].T  # [R, n]
        cumulative = weighted.cumsum(1)
        total = cumulative[:, -1:]  # [R, 1]
        mass = uniform(self.keys, call, batch_size) * total  # [R, N], in [0, total)
        index = torch.searchsorted(cumulative, mass, right=True).clamp_(max=stored - 1)
        chosen = weighted.gather(1, index)
        probability = chosen / total
        smallest = weighted.min(1, keepdim=True).values  # P_min's numerator
        weight = (smallest / chosen).pow(beta)
        return index.T, probability.T, weight.T.to(torch.float32)

    def update(self, index: torch.Tensor, td_error: torch.Tensor) -> None:
        """Sampled items [N, R] take their new priority ``|td_error| + PRIORITY_EPS``."""
        priority = td_error.detach().abs().to(torch.float64) + PRIORITY_EPS  # [N, R]
        runs = torch.arange(index.shape[1]).expand_as(index)
        self.weighted[index, runs] = priority.pow(self.alpha)
        self.max_priority = torch.maximum(self.max_priority, priority.max(0).values)
