"""The DQN arm's parameters (:class:`Args`) and their checks (:func:`validate_dqn`).

The algorithm fields of :class:`Args` are the ``dqn`` arm's ``params``; the first fields
(runs, minutes, seed ...) belong to the chunk and the script. What the parameters mean:
:mod:`neorl_torch.baselines.dqn`, docs/baselines.md and docs/dqn-tuning.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from neorl_torch.baselines.common import (
    CommonArgs,
    algorithm_fields,
    common,
    param,
    params_from_dict,
)
from neorl_torch.train.chunks import TASKS, check_task

OBSERVATIONS = ("vector", "nres", "pixels")
#: Allowed action repeats: divisors of the 10 game steps of a 0.2 s batch.
ACTION_REPEATS = (1, 2, 5, 10)
#: How the nres first layer learns (``Args.first_layer``).
FIRST_LAYERS = ("exact", "lazy")
#: Most units of a hidden layer (or channels of a convolution), and most hidden layers: past
#: them the networks cannot be built (hidden 10**9: 76 GB; depth 10**6 took a minute to fail).
MAX_WIDTH = 16_384
MAX_DEPTH = 64


@dataclass
class Args(CommonArgs):
    """DQN parameters; the algorithm fields are the ``dqn`` arm's ``params``.

    ``task`` (a common argument): waterworld, or watermaze with observation pixels.
    """

    # Common arguments: CommonArgs' (runs, minutes, seed, threads, tb_dir, task), and
    device: str = common("cpu")
    """torch device of the Q-networks, the loss and the replay: cpu, or a CUDA device"""

    # Algorithm specific arguments
    observation: str = param("vector", choices=OBSERVATIONS)
    """network input: vector (normalised flat observation) or nres (PC + OVC one-hots, 1508) on
    WaterWorld; pixels (the 32 x 32 image, convolutional network) on the water maze"""
    hidden: int = param(128, low=1, high=MAX_WIDTH)
    """units per hidden layer (vector, nres)"""
    depth: int = param(2, low=1, high=MAX_DEPTH)
    """hidden layers (vector, nres)"""
    conv_channels: int = param(8, low=1, high=MAX_WIDTH)
    """pixels: channels of the first convolution (the second has twice as many)"""
    conv_hidden: int = param(64, low=1, high=MAX_WIDTH)
    """pixels: units of the fully connected layer after the convolutions"""
    lr: float = param(5e-4, low=0, low_open=True)
    """Adam learning rate"""
    gamma: float = param(0.99, low=0, high=1, high_open=True)
    """discount factor (per game step)"""
    buffer_size: int = param(100_000, low=1)
    """replay capacity, transitions per run"""
    batch_size: int = param(64, low=1)
    """minibatch size per run and gradient step"""
    learning_starts: int = param(1000, low=0)
    """game steps before the first gradient step"""
    train_every: int = param(4, low=1)
    """game steps per gradient step"""
    tau: float = param(0.005, low=0, high=1, low_open=True)
    """soft target update rate per gradient step (used when target_every is 0)"""
    target_every: int = param(0, low=0)
    """hard target update every this many gradient steps (0: soft updates with tau)"""
    double_dqn: bool = param(True)
    """double DQN targets (the online network picks the next action)"""
    action_repeat: int = param(5, choices=ACTION_REPEATS,
                               why="a divisor of the 10 game steps of a batch")
    """game steps each decision is held for (frame skip; a divisor of the 10 steps of a batch);
    the learner sees one transition per decision, its reward discounted over the held steps"""
    epsilon_start: float = param(1.0, low=0, high=1)
    """exploration rate at the start"""
    epsilon_end: float = param(0.05, low=0, high=1)
    """exploration rate after the annealing"""
    epsilon_minutes: float = param(3.0, low=0)
    """game minutes of linear annealing from epsilon_start to epsilon_end"""
    reward_after_minutes: float | None = param(None, low=0)
    """the learner sees reward 0 before this game minute (latent learning); none: always"""
    first_layer: str = param("lazy", choices=FIRST_LAYERS)
    """nres: how the first layer's weights learn: lazy (lazy Adam, torch.optim.SparseAdam's
    update: only the rows a minibatch reads move; their soft target updates are caught up in
    closed form when read; docs/dqn-tuning.md) or exact (dense Adam and soft target updates over
    every row)"""
    share_ovc: bool = param(False)
    """nres: all creeps share one OVC block (754 inputs, as linear Q's default) instead of one
    block per creep slot (1508)"""
    n_step: int = param(1, low=1)
    """decisions per transition: the learner's target is the discounted reward of n decisions,
    then gamma^(n action_repeat) times the target network's value n decisions on (n-step
    returns, truncated at a trial's end on the water maze); 1: one-step DQN"""
    dueling: bool = param(False)
    """dueling head (Wang et al. 2016): Q = V + A - mean(A), V and A linear heads on the last
    hidden layer"""
    linear_skip: bool = param(False)
    """vector, nres: add a linear map of the input to the action values (zero at the start), so
    the network contains linear Q's model; the torchrl loop only"""
    prioritized: bool = param(False)
    """prioritized replay (Schaul et al. 2016, proportional): a run samples its transitions with
    probability p_i^per_alpha / sum_k p_k^per_alpha, p_i = |TD error| + 1e-6 (new ones the run's
    largest yet), and weights their loss by (P_min / P(i))^beta; the torchrl loop only"""
    per_alpha: float = param(0.6, low=0)
    """prioritized: how much the priorities count (0: uniform sampling)"""
    per_beta: float = param(0.4, low=0, high=1)
    """prioritized: importance-sampling exponent at the start, annealed linearly to 1"""
    per_beta_minutes: float = param(15.0, low=0)
    """prioritized: game minutes over which beta rises from per_beta to 1"""


PARAMS = algorithm_fields(Args)


def validate_dqn(params: dict[str, Any], where: str, task: str = "waterworld") -> Args:
    """Check a DQN arm's parameters (the algorithm fields of :class:`Args`) against its task.

    Each field as its declaration allows (:func:`~neorl_torch.baselines.common.params_from_dict`),
    then the fields together and the observation against the task.

    Returns:
        Args: the typed parameters (the common fields at their defaults).

    Raises:
        ConfigError: naming the bad key, e.g. "arm DQN.params.lr must be a number > 0, got -1".
    """
    from neorl_torch.config import ConfigError

    args = params_from_dict(Args, params, where)
    if args.linear_skip and args.observation == "pixels":
        raise ConfigError(f"{where}.linear_skip works on observation 'vector' or 'nres', not "
                          "'pixels'")
    check_observation(task, args.observation, where)
    return args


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

