"""The DQN arm's parameters (:class:`Args`) and their checks (:func:`validate_dqn`).

The algorithm fields of :class:`Args` are the ``dqn`` arm's ``params``; the first fields
(runs, minutes, seed ...) belong to the chunk and the script. What the parameters mean:
:mod:`neorl_torch.baselines.dqn`, docs/baselines.md and docs/dqn-tuning.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from neorl_torch.baselines.common import (
    algorithm_fields,
    check_bool,
    check_choice,
    check_keys,
    check_number,
    common,
)
from neorl_torch.train.chunks import TASKS, check_task

OBSERVATIONS = ("vector", "nres", "pixels")
#: Allowed action repeats: divisors of the 10 game steps of a 0.2 s batch.
ACTION_REPEATS = (1, 2, 5, 10)
#: How the nres first layer learns (``Args.first_layer``).
FIRST_LAYERS = ("exact", "lazy")


@dataclass
class Args:
    """DQN parameters; the algorithm fields are the ``dqn`` arm's ``params``."""

    # Common arguments
    runs: int = common(4)
    """independent runs (agents, each in its own world), batched"""
    minutes: float = common(15.0)
    """game minutes per run"""
    seed: int = common(1)
    """seed of the arm; run r draws from (seed, r)"""
    threads: int = common(1)
    """CPU threads for torch"""
    tb_dir: str | None = common(None)
    """TensorBoard folder (none: no logs)"""
    task: str = common("waterworld")
    """waterworld or watermaze (script only; the water maze needs observation pixels)"""
    device: str = common("cpu")
    """torch device of the Q-networks, the loss and the replay: cpu, or a CUDA device"""

    # Algorithm specific arguments
    observation: str = "vector"
    """network input: vector (normalised flat observation) or nres (PC + OVC one-hots, 1508) on
    WaterWorld; pixels (the 32 x 32 image, convolutional network) on the water maze"""
    hidden: int = 128
    """units per hidden layer (vector, nres)"""
    depth: int = 2
    """hidden layers (vector, nres)"""
    conv_channels: int = 8
    """pixels: channels of the first convolution (the second has twice as many)"""
    conv_hidden: int = 64
    """pixels: units of the fully connected layer after the convolutions"""
    lr: float = 5e-4
    """Adam learning rate"""
    gamma: float = 0.99
    """discount factor (per game step)"""
    buffer_size: int = 100_000
    """replay capacity, transitions per run"""
    batch_size: int = 64
    """minibatch size per run and gradient step"""
    learning_starts: int = 1000
    """game steps before the first gradient step"""
    train_every: int = 4
    """game steps per gradient step"""
    tau: float = 0.005
    """soft target update rate per gradient step (used when target_every is 0)"""
    target_every: int = 0
    """hard target update every this many gradient steps (0: soft updates with tau)"""
    double_dqn: bool = True
    """double DQN targets (the online network picks the next action)"""
    action_repeat: int = 5
    """game steps each decision is held for (frame skip; a divisor of the 10 steps of a batch);
    the learner sees one transition per decision, its reward discounted over the held steps"""
    epsilon_start: float = 1.0
    """exploration rate at the start"""
    epsilon_end: float = 0.05
    """exploration rate after the annealing"""
    epsilon_minutes: float = 3.0
    """game minutes of linear annealing from epsilon_start to epsilon_end"""
    reward_after_minutes: float | None = None
    """the learner sees reward 0 before this game minute (latent learning); none: always"""
    first_layer: str = "lazy"
    """nres: how the first layer's weights learn: lazy (lazy Adam, torch.optim.SparseAdam's
    update: only the rows a minibatch reads move; their soft target updates are caught up in
    closed form when read; docs/dqn-tuning.md) or exact (dense Adam and soft target updates over
    every row)"""
    share_ovc: bool = False
    """nres: all creeps share one OVC block (754 inputs, as linear Q's default) instead of one
    block per creep slot (1508)"""
    n_step: int = 1
    """decisions per transition: the learner's target is the discounted reward of n decisions,
    then gamma^(n action_repeat) times the target network's value n decisions on (n-step
    returns, truncated at a trial's end on the water maze); 1: one-step DQN"""
    dueling: bool = False
    """dueling head (Wang et al. 2016): Q = V + A - mean(A), V and A linear heads on the last
    hidden layer"""
    linear_skip: bool = False
    """vector, nres: add a linear map of the input to the action values (zero at the start), so
    the network contains linear Q's model; the torchrl loop only"""
    prioritized: bool = False
    """prioritized replay (Schaul et al. 2016, proportional): a run samples its transitions with
    probability p_i^per_alpha / sum_k p_k^per_alpha, p_i = |TD error| + 1e-6 (new ones the run's
    largest yet), and weights their loss by (P_min / P(i))^beta; the torchrl loop only"""
    per_alpha: float = 0.6
    """prioritized: how much the priorities count (0: uniform sampling)"""
    per_beta: float = 0.4
    """prioritized: importance-sampling exponent at the start, annealed linearly to 1"""
    per_beta_minutes: float = 15.0
    """prioritized: game minutes over which beta rises from per_beta to 1"""


PARAMS = algorithm_fields(Args)


#: Most units of a hidden layer (or channels of a convolution), and most hidden layers.
MAX_WIDTH = 16_384
MAX_DEPTH = 64


def validate_dqn(params: dict[str, Any], where: str, task: str = "waterworld") -> None:
    """Check a DQN arm's parameters (the algorithm fields of :class:`Args`) against its task.

    Raises:
        ConfigError: naming the bad key, e.g. "arm DQN.params.lr must be a number > 0, got -1".
    """
    check_keys(params, PARAMS, where)
    check_choice(params, "observation", where, OBSERVATIONS)
    # Upper bounds past which the networks cannot be built (hidden 10**9: 76 GB; depth 10**6
    # took a minute to fail).
    check_number(params, "hidden", where, 1, MAX_WIDTH, integer=True)
    check_number(params, "depth", where, 1, MAX_DEPTH, integer=True)
    check_number(params, "conv_channels", where, 1, MAX_WIDTH, integer=True)
    check_number(params, "conv_hidden", where, 1, MAX_WIDTH, integer=True)
    check_number(params, "lr", where, 0, low_open=True)
    check_number(params, "gamma", where, 0, 1, high_open=True)
    check_number(params, "buffer_size", where, 1, integer=True)
    check_number(params, "batch_size", where, 1, integer=True)
    check_number(params, "learning_starts", where, 0, integer=True)
    check_number(params, "train_every", where, 1, integer=True)
    check_number(params, "tau", where, 0, 1, low_open=True)
    check_number(params, "target_every", where, 0, integer=True)
    check_bool(params, "double_dqn", where)
    if params.get("action_repeat", 1) not in ACTION_REPEATS:
        from neorl_torch.config import ConfigError

        raise ConfigError(
            f"{where}.action_repeat must be one of {list(ACTION_REPEATS)} (a divisor of the "
            f"10 game steps of a batch), got {params['action_repeat']!r}"
        )
    check_number(params, "epsilon_start", where, 0, 1)
    check_number(params, "epsilon_end", where, 0, 1)
    check_number(params, "epsilon_minutes", where, 0)
    check_number(params, "reward_after_minutes", where, 0, optional=True)
    check_choice(params, "first_layer", where, FIRST_LAYERS)
    check_bool(params, "share_ovc", where)
    check_number(params, "n_step", where, 1, integer=True)
    check_bool(params, "dueling", where)
    check_bool(params, "linear_skip", where)
    check_bool(params, "prioritized", where)
    if params.get("linear_skip") and params.get("observation") == "pixels":
        from neorl_torch.config import ConfigError

        raise ConfigError(f"{where}.linear_skip works on observation 'vector' or 'nres', not "
                          "'pixels'")
    check_number(params, "per_alpha", where, 0)
    check_number(params, "per_beta", where, 0, 1)
    check_number(params, "per_beta_minutes", where, 0)
    check_observation(task, params.get("observation", Args.observation), where)


def check_observation(task: str, observation: str, where: str) -> None:
    """Raise ConfigError unless the observation mode fits the task.

    ``vector`` and ``nres`` read WaterWorld's creeps; ``pixels`` reads the water maze's image.
    """
    from neorl_torch.config import ConfigError

    check_task(task, TASKS, "kind 'dqn'", where)
    if observation == "pixels" and task != "watermaze":
        raise ConfigError(
            f"{where}.observation='pixels' reads the water maze's image and needs "
            f"task 'watermaze', got task={task!r} (use 'vector' or 'nres' on WaterWorld)"
        )
    if observation != "pixels" and task == "watermaze":
        raise ConfigError(
            f"{where}.observation={observation!r} reads WaterWorld's creeps and "
            f"needs task 'waterworld'; on task 'watermaze' use params.observation='pixels'"
        )

