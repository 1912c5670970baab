# DQN baseline on the batched WaterWorld (and water maze) with torchrl: R independent Q-networks.
"""DQN (Mnih et al. 2015) on WaterWorld, R independent runs batched as one torchrl pipeline.

Arm kind ``dqn``. Every run is its own agent: its own Q-network, target network, replay data and
exploration, in its own world. The R networks are one ``MultiAgentMLP(share_params=False)``
(parameters stacked ``[R, ...]``, evaluated with one vmapped call: ``[R, D] -> [R, A]`` when acting,
``[N, R, D] -> [N, R, A]`` when learning). The replay storage is ``[N, R]`` (one item = one step of
all R worlds), so every sample gives each run its own minibatch of its own transitions; the loss
(torchrl ``DQNLoss``, ``reduction="none"``) is averaged over samples and summed over runs, so each
run's gradient is exactly its own (Adam is element-wise, and no gradient clipping couples runs).

The task is continuing (``done`` is never set): every transition bootstraps. The learner sees the
game reward, or 0 until ``reward_after_minutes`` (latent learning, E3); the reported proficiency is
always the true game reward.

Observations (``observation``):

- ``vector``: the flat observation [4 + 5C], normalised: positions / W, agent velocity / its
  maximum speed, creep velocity / creep maximum speed, kind (+1 green, -1 red) as is.
- ``nres``: the NRES features the neoRL PC+OVC agent reads: the multi-resolution place-cell map
  of the agent's position (377 one-hot features, 6 active) and, for each creep slot, the
  multi-resolution object-vector map of agent - creep (3 x 377, 6 active each), concatenated to
  1508 inputs. An OVC block is signed by its creep's anticipated reward (+1 green, -1 red): the
  neoRL agent weights each OVC stream by that reward (its desire); without it nothing in the input
  tells green from red. Built from :mod:`neorl_torch.nres.modalities` feature indices.
- ``pixels`` (task ``watermaze`` only; see "Water maze" below): the maze's 32 x 32 grey image.

``vector`` and ``nres`` read WaterWorld's creeps and run on task ``waterworld`` only; ``pixels``
runs on task ``watermaze`` only (a ConfigError names ``params.observation`` otherwise).

Defaults (DQN literature, scaled to 15-minute runs of 45 000 game steps, then tuned): Adam
lr 5e-4, gamma 0.99 per game step, Huber loss, double DQN, soft target update tau 0.005 per
gradient step, replay 100 000 transitions per run (never full in 15 minutes), batch 64 per run,
learning from game step 1000, one gradient step every 4 game steps, MLP 2 x 128 ReLU, epsilon
linear 1.0 -> 0.05 over 3 game minutes, and each decision held for 5 game steps (0.1 s): at 50
steps/s one action changes the velocity by 62.5 px/s, a small part of typical speeds of a few
hundred px/s, so per-step action values hardly differ (the action-gap problem that frame skip
answers in Atari DQN). The learner sees one transition per decision, with the reward discounted
over its 5 steps and gamma^5 between decisions. On nres the first layer (1508 x 128 weights per
run, about 37 % of its rows read by a minibatch) learns lazily (``first_layer: lazy``,
:mod:`~neorl_torch.baselines.dqn_lazy`): lazy Adam, the update of ``torch.optim.SparseAdam``, moves
only the rows the minibatch reads, and their soft target updates are caught up in closed form
when the rows are read; ``first_layer: exact`` runs dense Adam over every row. On 2 x 20 runs of
10 game minutes the two gave the same final R/s and curves within their intervals; the lazy one
learns 1.4 times faster per CPU-second (``docs/dqn-tuning.md``).

How the defaults were chosen (tuning runs, speed, results with the defaults, on WaterWorld and
on the water maze): ``docs/dqn-tuning.md``.

Water maze (``task: watermaze``, ``observation: pixels``). The env is
:class:`~neorl_torch.envs.watermaze.WaterMazeTorchEnv`; the input is its ``pixels`` image
[1, 32, 32] (cues on the walls and the agent; the platform is never drawn), one frame, so the
velocity is not observed (as for the neoRL latent arm). The R networks
(:class:`~neorl_torch.baselines.dqn_networks.PixelQNetwork`) are, per run: conv 4x4 stride 2 with
``conv_channels`` (8) channels, conv 4x4 stride 2 with 2 x as many (16), ReLU after each (32 -> 16
-> 8), a ``conv_hidden`` (64) unit ReLU layer and the 4 action values; both convolutions of all runs
are one grouped convolution (groups = R, in channels_last layout, 1.5-3x faster on CPU than the
default), the dense layers one ``MultiAgentMLP``.
Reaching the platform ends a trial (the agent restarts on the edge), so it is a terminal
transition for the learner (no bootstrap across the restart); a timeout is not (time is not in
the image): it bootstraps from the image where the agent arrived, before the restart
(``pre_reset``). Images are stored in the replay as uint8 (1 KiB each), and the storage holds at
most the chunk's decisions (20 minutes at action_repeat 5: 12 000 per run, 240 MiB at R = 10).
The other settings are the WaterWorld defaults. Reported: "green" = platform reaches per 0.2 s
batch, "red" = 0, and ``metrics["escape_latency_s"]``: per run, the mean escape latency of the
trials that end in the last 10 % of game time (as the neoRL arm), NaN if none.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn

from neorl_torch import keys
from neorl_torch.agent.random import run_keys, uniform
from neorl_torch.baselines.common import (
    algorithm_fields,
    args_from_request,
    check_bool,
    check_choice,
    check_keys,
    check_number,
    common,
    parse_args,
    run_script,
    torch_seed,
)
from neorl_torch.baselines.dqn_lazy import sparse_adam_rows
from neorl_torch.baselines.dqn_networks import PixelQNetwork, QNetwork, dueling_q
from neorl_torch.baselines.dqn_replay import RunPriorities
from neorl_torch.baselines.dqn_step import FusedLearner
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.engine import KIND_GREEN, KIND_RED
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.envs.watermaze import PIXELS, REACHED, WaterMazeConfig, WaterMazeTorchEnv
from neorl_torch.train.chunks import TASKS, ArmResult, ChunkRequest, check_task
from neorl_torch.train.clock import steps_per_batch, total_steps
from neorl_torch.train.recorder import BATCH_SECONDS, Recorder
from neorl_torch.train.saved_agent import SavedAgent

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


def make_env(request: ChunkRequest) -> WaterWorldTorchEnv | WaterMazeTorchEnv:
    """R = len(run_ids) fresh worlds (or water mazes); world r draws from (seed, run_ids[r])."""
    env_cls = WaterMazeTorchEnv if request.task == "watermaze" else WaterWorldTorchEnv
    return env_cls(
        len(request.run_ids), request.world, seed=request.seed, world_ids=request.run_ids
    )


# ---------------------------------------------------------------------------- NETWORK
def make_q_network(args: Args, world: WaterWorldConfig | WaterMazeConfig, run_ids: list[int],
                   seed: int) -> Any:
    """R Q-networks as one torchrl ``QValueActor``.

    :class:`QNetwork` on ``observation`` (vector, nres; ``world`` a WaterWorldConfig) or
    :class:`PixelQNetwork` on ``pixels`` (``world`` a WaterMazeConfig).
    """
    from torchrl.modules import QValueActor

    if args.observation == "pixels":
        net: nn.Module = PixelQNetwork(
            args.conv_channels, args.conv_hidden, world, run_ids, seed,  # type: ignore[arg-type]
            dueling=args.dueling,
        )
        in_key = PIXELS
    else:
        net = QNetwork(
            args.observation, args.hidden, args.depth, world, run_ids, seed,  # type: ignore[arg-type]
            share_ovc=args.share_ovc, dueling=args.dueling, linear_skip=args.linear_skip,
        )
        in_key = keys.OBSERVATION
    return QValueActor(net, in_keys=[in_key], action_space="categorical")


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


def linear_schedule(start: float, end: float, duration: float, t: float) -> float:
    """Linear from ``start`` at t = 0 to ``end`` at t = duration, then constant."""
    if duration <= 0:
        return end
    return start + (end - start) * min(t / duration, 1.0)


# ---------------------------------------------------------------------------- LEARNER
class DQNLearner:
    """The learning half of the Collector loop: the replay, ``DQNLoss``, target updates, Adam.

    :meth:`learn` takes a collector batch [R, T] whose first step is a decision: it stores one
    transition per decision and makes the gradient steps due. The Collector loop learns through
    it, and so does a saved agent that keeps learning (:class:`SavedDQN`): its state (target
    networks, Adam's moments, the counters and optionally the replay) is what an agent file
    keeps (:meth:`saved_state`, :meth:`load_state`).

    Args:
        args (Args): the hyperparameters.
        actor: the R Q-networks (:func:`make_q_network`), on ``device``; they learn in place.
        capacity (int): replay items [R] kept (at most ``args.buffer_size``).
        seed (int): the arm's seed (the replay's sampling stream).
        maze (bool): the water maze's pixels (terminal reaches, images kept as uint8).
        device (torch.device): where the loss and the replay live.
        steps_per_second (int): game steps per second of the world (the hidden reward's clock).
        run_ids (list[int]): the runs, in batch order (prioritized replay's per-run draws).

    With ``prioritized`` each run samples its minibatch from its own priorities
    (:class:`~neorl_torch.baselines.dqn_replay.RunPriorities`, the items of the shared
    ``[n, R]`` storage gathered run by run) and weights each sample's loss by its
    importance-sampling weight; the sampled items then take their new |TD error| as priority.
    """

    def __init__(self, args: Args, actor: Any, capacity: int, seed: int, maze: bool,
                 device: torch.device, steps_per_second: int,
                 run_ids: list[int] | None = None) -> None:
        from torchrl.data import LazyTensorStorage, ReplayBuffer
        from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

        self.args, self.maze, self.actor = args, maze, actor
        self.steps_per_second = steps_per_second
        self.obs_key = PIXELS if maze else keys.OBSERVATION
        self.loss_module = DQNLoss(
            actor,
            action_space="categorical",
            delay_value=True,
            double_dqn=args.double_dqn,
            loss_function="smooth_l1",  # Huber
            reduction="none",  # [N, R]: reduced below so each run's gradient is its own
        )
        # per transition: n_step decisions of action_repeat game steps
        self.loss_module.make_value_estimator(gamma=args.gamma**(args.action_repeat * args.n_step))
        if args.target_every > 0:
            self.target_updater: Any = HardUpdate(
                self.loss_module, value_network_update_interval=args.target_every
            )
        else:
            self.target_updater = SoftUpdate(self.loss_module, tau=args.tau)
        net = actor.module[0].module
        self.lazy = args.observation == "nres" and args.first_layer == "lazy"
        if self.lazy:  # lazy Adam (sparse_adam_rows) on the first weight; the target updates
            # are eager
            self.first, self.rows_shape = net.first.weight, first_rows_shape(net)
            self.net = net
            self.lazy_state = [torch.zeros(self.rows_shape, device=self.first.device)
                               for _ in range(2)]  # m, v
        dense = [p for p in self.loss_module.parameters()
                 if not (self.lazy and p is net.first.weight)]
        self.optimizer = torch.optim.Adam(dense, lr=args.lr, fused=True)  # element-wise
        self.replay = ReplayBuffer(
            # items are [R]: the storage is [N, R]
            storage=LazyTensorStorage(capacity, device=device),
            batch_size=args.batch_size,
            generator=torch.Generator().manual_seed(torch_seed(seed, "dqn-replay")),
        )
        self.stored_keys = [self.obs_key, keys.ACTION, (keys.NEXT, self.obs_key),
                            (keys.NEXT, keys.REWARD), (keys.NEXT, keys.DONE),
                            (keys.NEXT, keys.TERMINATED)]
        #: the keys of a collector batch :meth:`learn` reads
        self.batch_keys = [*self.stored_keys, *(
            [(keys.NEXT, REACHED), (keys.NEXT, keys.PRE_RESET, PIXELS)] if maze else [])]
        self.updates_due, self.updates = 0.0, 0
        #: game step at which the replay started filling: learning starts learning_starts
        #: game steps later (0 in training; a loaded agent without its replay waits again)
        self.replay_from = 0
        #: n_step > 1: the last n_step - 1 decisions [R, n_step - 1], waiting for the
        #: decisions that complete their returns (not saved: a loaded agent starts without)
        self.pending: TensorDictBase | None = None
        self.priorities: RunPriorities | None = None
        if args.prioritized:
            runs = list(run_ids) if run_ids is not None else list(range(actor_runs(actor)))
            self.priorities = RunPriorities(capacity, seed, runs, args.per_alpha)
        #: the last learn call's prioritized-replay figures for TensorBoard (empty: none)
        self.replay_stats: dict[str, float] = {}

    def n_step(self, data: TensorDictBase) -> TensorDictBase:
        """Decisions [R, M] -> their n-step transitions [R, M'] (:func:`n_step_returns`).

        The decisions of earlier batches still waiting come first; the last ``n_step - 1``
        decisions wait in turn, so every decision's transition is stored once, one batch late
        where its window reaches into the next batch.
        """
        n = self.args.n_step
        if self.pending is not None:
            data = torch.cat([self.pending, data], dim=1)
        R, M = data.shape
        keep = min(n - 1, M)
        self.pending = data[:, M - keep:].clone() if keep else None
        if M < n:
            return data[:, :0]
        terminated = data.get((keys.NEXT, keys.TERMINATED), None)
        if terminated is not None:
            terminated = terminated.squeeze(-1)
        returns, end, ended = n_step_returns(
            data.get((keys.NEXT, keys.REWARD)).squeeze(-1), n,
            self.args.gamma**self.args.action_repeat, terminated)
        width = returns.shape[1]
        nxt = data.get(keys.NEXT)[torch.arange(R).unsqueeze(1), torch.arange(width) + end]
        nxt.set(keys.REWARD, returns.unsqueeze(-1))
        if terminated is not None:
            nxt.set(keys.TERMINATED, ended.unsqueeze(-1))
            nxt.set(keys.DONE, ended.unsqueeze(-1))
        out = data[:, :width].exclude(keys.NEXT)
        out.set(keys.NEXT, nxt)
        return out

    def learn(self, batch: TensorDictBase, step: int
              ) -> tuple[torch.Tensor, list[float], list[float]]:
        """Store the batch [R, T] (game steps ``step`` to ``step + T``), then learn.

        Returns:
            (learner_reward [R, T, 1], td_loss, abs_td): the reward the learner saw, and the
            loss and mean |TD error| of each gradient step.
        """
        args = self.args
        T = batch.shape[1]
        steps_per_minute = 60 * self.steps_per_second
        # ALGO LOGIC: store the transitions; the learner's reward may be hidden
        data = batch.select(*self.stored_keys)
        if self.maze:
            # A reach ends the trial: no bootstrap across the restart. A timeout does not
            # (time is not in the state): bootstrap from where the agent was, before restart.
            reached = batch.get((keys.NEXT, REACHED)).unsqueeze(-1)  # [R, T, 1]
            data.set((keys.NEXT, keys.TERMINATED), reached)
            data.set((keys.NEXT, keys.DONE), reached)
            data.set((keys.NEXT, PIXELS), batch.get((keys.NEXT, keys.PRE_RESET, PIXELS)))
        if args.reward_after_minutes is not None:
            hidden_steps = args.reward_after_minutes * steps_per_minute - step  # of this batch
            if hidden_steps > 0:
                seen = (torch.arange(T) >= hidden_steps).to(torch.float32)  # [T]
                reward = data.get((keys.NEXT, keys.REWARD))  # [R, T, 1]
                data.set((keys.NEXT, keys.REWARD), reward * seen.view(1, T, 1))
        learner_reward = data.get((keys.NEXT, keys.REWARD))
        data = decisions(data, args.action_repeat, args.gamma)
        if args.n_step > 1:
            data = self.n_step(data)
        if self.maze:  # images as uint8 in the replay (4 times less memory; 1/255 steps)
            for key in (PIXELS, (keys.NEXT, PIXELS)):
                data.set(key, (data.get(key) * 255).round_().to(torch.uint8))
        if data.shape[1]:
            written = self.replay.extend(data.transpose(0, 1))  # T / action_repeat items of [R]
            if self.priorities is not None:
                self.priorities.added(torch.as_tensor(written).cpu())
        step += T

        # ALGO LOGIC: gradient steps, each on a minibatch [batch_size, R]
        td_loss, abs_td = [], []
        if step - self.replay_from >= args.learning_starts:
            self.updates_due += T / args.train_every
            weights, max_priorities = [], []
            while self.updates_due >= 1:
                self.updates_due -= 1
                if self.priorities is None:
                    sample = self.replay.sample()
                else:  # each run its own indices, by its priorities (run by run gathered)
                    beta = linear_schedule(args.per_beta, 1.0,
                                           args.per_beta_minutes * steps_per_minute, step)
                    index, _, weight = self.priorities.sample(
                        len(self.replay), args.batch_size, self.updates, beta)
                    runs = torch.arange(index.shape[1]).expand_as(index)
                    sample = self.replay.storage._storage[index.to(self.replay.storage.device),
                                                          runs.to(self.replay.storage.device)]
                loss = self.loss_module(sample)["loss"]  # [N, R]
                if self.priorities is not None:
                    # td_error: DQNLoss's squared TD error of each sample
                    self.priorities.update(
                        index, sample.get("td_error").sqrt().reshape(index.shape).cpu())
                    loss = loss * weight.to(loss.device).reshape(loss.shape)  # importance
                    weights.append(weight.mean().item())
                    max_priorities.append(self.priorities.max_priority.max().item())
                self.optimizer.zero_grad()
                if self.lazy:  # not the optimizer's: zeroed here
                    self.first.grad = None
                loss.mean(0).sum().backward()
                self.optimizer.step()
                if self.lazy:
                    first = self.first
                    index = self.net.input.sparse(sample.get(self.obs_key))[0]  # [N, R, n]
                    runs = torch.arange(index.shape[1], device=index.device).view(1, -1, 1)
                    rows = (index + runs * first.shape[1]).flatten().unique()
                    with torch.no_grad():
                        sparse_adam_rows(first.view(self.rows_shape),
                                         first.grad.view(self.rows_shape), *self.lazy_state,
                                         rows, self.updates + 1, args.lr)
                self.target_updater.step()
                self.updates += 1
                td_loss.append(loss.detach().mean().item())
                abs_td.append(sample.get("td_error").sqrt().mean().item())
            self.replay_stats = {} if not weights else {
                "per/mean_is_weight": sum(weights) / len(weights),
                "per/max_priority": max(max_priorities)}
        return learner_reward, td_loss, abs_td

    # ------------------------------------------------------------------ saved state
    def saved_state(self, replay: bool) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """What continued learning needs, runs first: (per run [R, ...], shared).

        Per run: ``target.<name>`` (the target networks), ``adam.exp_avg.<name>`` and
        ``adam.exp_avg_sq.<name>`` (Adam's moments) for every parameter ``<name>`` of the
        actor and, with ``replay``, the replay's items oldest first (``replay.*``, see
        :func:`replay_tensors`). Shared: ``adam.step``, ``updates``, ``updates_due``,
        ``replay.generator`` (the sampling stream) and ``replay.from``.
        """
        targets = self.loss_module.target_value_network_params
        named = dict(self.actor.named_parameters())
        target = {name: targets.get(tuple(name.split("."))) for name in named}
        moments = None
        if self.lazy:
            name = next(n for n, p in named.items() if p is self.first)
            moments = {name: tuple(t.view(self.first.shape) for t in self.lazy_state)}
        per_run, shared = learner_state(self.actor, target, self.optimizer, self.updates,
                                        self.updates_due, self.replay._rng, self.replay_from,
                                        self._replay_items() if replay else None, moments)
        if self.priorities is not None:  # the largest priority each run has seen
            per_run["per.max_priority"] = self.priorities.max_priority.clone()
        if replay and self.pending is not None:  # n-step: the decisions still waiting
            per_run.update(pending_tensors(self.pending, self.obs_key))
        return per_run, shared

    def _replay_items(self) -> dict[str, torch.Tensor]:
        """The replay's items [R, n, ...], oldest first."""
        n = len(self.replay)
        if n == 0:
            return {}
        storage = self.replay.storage._storage
        cursor = self.replay._writer._cursor
        order = torch.arange(n) if n < self.replay.storage.max_size else \
            torch.cat([torch.arange(cursor, n), torch.arange(cursor)])
        items = replay_tensors(storage[order.to(storage.device)], self.obs_key)
        if self.priorities is not None:  # p^alpha of each item, [R, n]
            items[PRIORITY_ENTRY] = self.priorities.weighted[order].T.clone()
        return items

    def load_state(self, state: dict[str, torch.Tensor], shared: dict[str, torch.Tensor],
                   steps: int) -> None:
        """Load :meth:`saved_state` (runs stacked); without a replay it starts empty again."""
        targets = self.loss_module.target_value_network_params
        named = dict(self.actor.named_parameters())
        device = next(iter(named.values())).device
        adam_step = shared["adam.step"]
        with torch.no_grad():
            for name, p in named.items():
                targets.get(tuple(name.split("."))).copy_(state[f"target.{name}"])
                if self.lazy and p is self.first:  # lazy Adam's moments (its step: updates)
                    for moment, kind in zip(self.lazy_state, ("exp_avg", "exp_avg_sq"),
                                            strict=True):
                        moment.copy_(state[f"adam.{kind}.{name}"].reshape(moment.shape))
                elif float(adam_step) > 0:
                    self.optimizer.state[p] = {
                        "step": adam_step.clone().to(device),
                        "exp_avg": state[f"adam.exp_avg.{name}"].clone().to(device),
                        "exp_avg_sq": state[f"adam.exp_avg_sq.{name}"].clone().to(device),
                    }
        self.updates = int(shared["updates"])
        self.updates_due = float(shared["updates_due"])
        self.replay._rng.set_state(shared["replay.generator"].clone())
        if self.priorities is not None:
            self.priorities.max_priority = state["per.max_priority"].to(torch.float64).cpu()
        self.pending = None
        if PENDING + "action" in state:
            self.pending = replay_items(
                {REPLAY + k[len(PENDING):]: v for k, v in state.items() if k.startswith(PENDING)},
                self.obs_key).to(device)
        if "replay.state" in state and state["replay.state"].shape[1] > 0:
            items = replay_items(state, self.obs_key).transpose(0, 1)  # [n, R]
            keep = self.replay.storage.max_size
            written = self.replay.extend(items[-keep:].to(device))
            if self.priorities is not None:
                self.priorities.weighted[torch.as_tensor(written).cpu()] = \
                    state[PRIORITY_ENTRY][:, -keep:].T.to(torch.float64).cpu()
            self.replay_from = int(shared["replay.from"])
        else:
            self.replay_from = int(steps)
        if self.args.target_every > 0:  # HardUpdate copies when its counter comes round
            self.target_updater.counter = self.updates % self.args.target_every


def learner_state(actor: Any, target: dict[str, torch.Tensor], optimizer: torch.optim.Adam,
                  updates: int, updates_due: float, generator: torch.Generator,
                  replay_from: int, replay: dict[str, torch.Tensor] | None,
                  moments: dict[str, tuple[torch.Tensor, torch.Tensor]] | None = None,
                  ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """A DQN learner's state as saved (:meth:`DQNLearner.saved_state`; the lean loop's too).

    Args:
        actor: the Q-networks; ``optimizer`` holds Adam's state of their parameters.
        target (dict): the target networks' tensor of each parameter name of ``actor``.
        optimizer: Adam over the actor's parameters.
        updates (int): gradient steps made.
        updates_due (float): the fraction of a gradient step due (``train_every``).
        generator: the replay's sampling stream.
        replay_from (int): the game step the replay started filling.
        replay (dict, optional): :func:`replay_tensors` of the replay; None leaves it out.
        moments (dict, optional): Adam's moments (exp_avg, exp_avg_sq) by parameter name, of
            parameters that ``optimizer`` does not update (the lazy first layer's).
    """
    per_run: dict[str, torch.Tensor] = {}
    adam_step = torch.zeros((), dtype=torch.float32)
    for name, p in actor.named_parameters():
        per_run[f"target.{name}"] = target[name].detach()
        state = optimizer.state.get(p, {})
        if moments is not None and name in moments:
            state = {"exp_avg": moments[name][0], "exp_avg_sq": moments[name][1]}
        for moment in ("exp_avg", "exp_avg_sq"):
            per_run[f"adam.{moment}.{name}"] = state.get(moment, torch.zeros_like(p)).detach()
        if "step" in state:
            adam_step = state["step"].detach().cpu().to(torch.float32).reshape(())
    shared = {"adam.step": adam_step,
              "updates": torch.tensor(int(updates)),
              "updates_due": torch.tensor(float(updates_due), dtype=torch.float64),
              "replay.generator": generator.get_state(),
              "replay.from": torch.tensor(int(replay_from))}
    return {**per_run, **(replay or {})}, shared


#: A prioritized replay's saved priorities (p^alpha per item, [R, n], oldest first).
PRIORITY_ENTRY = "replay.priority"
#: Prefixes of the saved replay's items and of the n-step decisions waiting to be stored
#: (``pending.state``, ... as ``replay.*``, [R, n_step - 1, ...]).
REPLAY, PENDING = "replay.", "pending."
#: A saved replay's entries and the keys of a replay item they hold.
REPLAY_ENTRIES = {"replay.state": None, "replay.action": (keys.ACTION,),
                  "replay.next_state": None, "replay.reward": (keys.NEXT, keys.REWARD),
                  "replay.done": (keys.NEXT, keys.DONE),
                  "replay.terminated": (keys.NEXT, keys.TERMINATED)}


def replay_tensors(items: TensorDictBase, obs_key: str) -> dict[str, torch.Tensor]:
    """Replay items [n, R] as per-run tensors [R, n, ...] (the ``replay.*`` entries).

    ``replay.state`` and ``replay.next_state`` are the observations the network reads (float32
    vectors on WaterWorld, uint8 images on the water maze), ``replay.action`` the decision
    (int64), ``replay.reward`` its discounted reward (float32), ``replay.done`` and
    ``replay.terminated`` whether it ended a trial (bool).
    """
    out = {}
    for name, key in REPLAY_ENTRIES.items():
        if name == "replay.state":
            key = (obs_key,)
        elif name == "replay.next_state":
            key = (keys.NEXT, obs_key)
        value = items.get(key)
        if name in ("replay.reward", "replay.done", "replay.terminated"):
            value = value.squeeze(-1)
        out[name] = value.transpose(0, 1).detach()
    return out


def pending_tensors(pending: TensorDictBase, obs_key: str) -> dict[str, torch.Tensor]:
    """n-step decisions still waiting [R, P] as ``pending.*`` entries (as ``replay.*``)."""
    items = replay_tensors(pending.transpose(0, 1), obs_key)
    return {PENDING + k[len(REPLAY):]: v for k, v in items.items()}


def replay_items(state: dict[str, torch.Tensor], obs_key: str) -> TensorDictBase:
    """The inverse of :func:`replay_tensors`: items [R, n] from the ``replay.*`` entries."""
    R, n = state["replay.action"].shape[:2]
    return TensorDict({
        obs_key: state["replay.state"], keys.ACTION: state["replay.action"],
        keys.NEXT: {obs_key: state["replay.next_state"],
                    keys.REWARD: state["replay.reward"].unsqueeze(-1),
                    keys.DONE: state["replay.done"].unsqueeze(-1),
                    keys.TERMINATED: state["replay.terminated"].unsqueeze(-1)},
    }, batch_size=[R, n])


def _check_replay(path: str, replay: dict[str, torch.Tensor], state: dict[str, torch.Tensor],
                  args: Args, priorities: bool = True) -> None:
    """Refuse saved replay entries that are incomplete or do not agree in their item count.

    ``priorities``: a prioritized arm's replay holds ``replay.priority`` (not its pending
    n-step decisions, which are checked as a replay too).
    """
    from neorl_torch.train.agent_file import AgentFileError

    entries = set(REPLAY_ENTRIES) | ({PRIORITY_ENTRY} if args.prioritized and priorities
                                     else set())
    missing = sorted(entries - set(replay))
    extra = sorted(set(replay) - entries)
    if missing or extra:
        raise AgentFileError(
            f"agent file {path!r} does not fit its config: its replay "
            + (f"lacks {missing[0]!r}" if missing else f"has an unknown tensor {extra[0]!r}")
        )
    counts = {name: t.shape[1] for name, t in replay.items()}  # [R, n, ...] once stacked
    if len(set(counts.values())) != 1:
        raise AgentFileError(
            f"agent file {path!r} is damaged: its replay entries hold different item counts "
            f"{counts}"
        )


# ---------------------------------------------------------------------------- LOOP
def run(request: ChunkRequest, lean: bool = True) -> ArmResult:
    """Run a chunk of R = len(run_ids) independent DQN agents for ``request.minutes``.

    On WaterWorld (vector and nres) the chunk runs in :func:`_run_lean`, the same algorithm
    without the torchrl plumbing, several times faster; ``lean=False`` (and the water maze)
    runs the Collector, ``DQNLoss`` and ``ReplayBuffer`` pipeline below.
    """
    from torchrl.collectors import Collector

    validate_dqn(request.params, request.arm, request.task)
    args = args_from_request(Args, request)
    torch.set_num_threads(request.threads)
    if lean and _lean_supported(request, args) and (request.device or "cpu") == "cpu":
        from threadpoolctl import threadpool_limits

        # scipy's BLAS (the compiled gradient step's products) on the chunk's threads, as torch
        with threadpool_limits(limits=request.threads, user_api="blas"):
            return _run_lean(request, args)
    maze = request.task == "watermaze"
    torch.set_num_threads(request.threads)
    world, R = request.world, len(request.run_ids)
    T = steps_per_batch(BATCH_SECONDS, world.steps_per_second)  # game steps per batch
    if T % args.action_repeat:
        from neorl_torch.config import ConfigError

        raise ConfigError(
            f"{request.arm}.action_repeat must divide the {T} game steps of a 0.2 s batch at "
            f"{world.steps_per_second} steps/s, got {args.action_repeat}"
        )
    steps_total = total_steps(request.minutes, world.steps_per_second, T)
    steps_per_minute = 60 * world.steps_per_second
    device = _device(request.device)

    # SETUP: env, R Q-networks, exploration, loss, target updates, replay
    env = make_env(request)
    actor = make_q_network(args, world, request.run_ids, request.seed).to(device)
    torch.manual_seed(torch_seed(request.seed, "dqn"))
    explore = EpsilonGreedy(request.seed, request.run_ids)
    policy = ActionRepeat(TensorDictSequential(actor, explore), args.action_repeat)
    learner = DQNLearner(args, actor, replay_capacity(args, request.minutes, world), request.seed,
                         maze, device, world.steps_per_second, request.run_ids)
    on_gpu = {} if device.type == "cpu" else {
        "policy_device": device, "env_device": "cpu", "storing_device": "cpu"}
    collector = Collector(
        env,
        policy,
        frames_per_batch=R * T,
        total_frames=-1,
        auto_register_policy_transforms=False,
        track_traj_ids=False,
        **on_gpu,
    )
    policy.restart()  # the collector's probe call was not a decision
    recorder = Recorder.for_chunk(request, {name: getattr(args, name) for name in PARAMS})

    step = 0
    recorder.start()
    try:
        batches = iter(collector)
        while step < steps_total:
            explore.eps = linear_schedule(
                args.epsilon_start, args.epsilon_end, args.epsilon_minutes * steps_per_minute, step
            )
            batch = next(batches)  # [R, T], acting with the current networks
            # ALGO LOGIC: store the transitions, then the gradient steps due (DQNLearner)
            learner_reward, td_loss, abs_td = learner.learn(batch, step)
            step += T

            # TRY NOT TO MODIFY: bins of the true game reward, progress, TensorBoard
            losses = {"q_values": batch.get("chosen_action_value").mean().item(),
                      "charts/epsilon": explore.eps}
            if td_loss:
                losses.update(td_loss=sum(td_loss) / len(td_loss),
                              abs_td_error=sum(abs_td) / len(abs_td), **learner.replay_stats)
            recorder.record(batch.get(keys.NEXT), losses, learner_reward)
    finally:
        collector.shutdown()
    saved = None
    if request.save_agents:
        saved = dqn_payloads(policy, explore, saved_config(request), request.run_ids, step,
                             learner.saved_state(request.save_replay))
    return recorder.result(saved)


def actor_runs(actor: Any) -> int:
    """R, the runs of a :func:`make_q_network` actor (its parameters are stacked [R, ...])."""
    return next(actor.parameters()).shape[0]


def first_rows_shape(net: QNetwork) -> tuple[int, int]:
    """The 2-D shape [R * D, H] of an nres network's first weight [R, D, H]."""
    R, D, H = net.first.weight.shape
    return R * D, H


def replay_capacity(args: Args, minutes: float, world: Any) -> int:
    """Replay items a run keeps: ``buffer_size``, or fewer when its ``minutes`` decide less.

    No run stores more items than it makes decisions; a saved agent that keeps learning keeps
    as many as its run could (a ring: the oldest go first).
    """
    T = steps_per_batch(BATCH_SECONDS, world.steps_per_second)
    decisions_total = total_steps(minutes, world.steps_per_second, T) // args.action_repeat
    return max(1, min(args.buffer_size, decisions_total))


def _device(name: str | None) -> torch.device:
    """The chunk's torch device (the CPU unless asked), checked."""
    from neorl_torch.agent.ovf import check_device
    from neorl_torch.config import ConfigError

    try:
        return check_device(name or "cpu")
    except ValueError as error:
        raise ConfigError(f"--device / device: {error}") from None


def main(argv: list[str] | None = None) -> ArmResult:
    """``python -m neorl_torch.baselines.dqn --runs 4 --minutes 2 --observation nres``."""
    args = parse_args(Args, argv, description=__doc__.splitlines()[0])
    return run_script("dqn", args, run, validate_dqn)


# ---------------------------------------------------------------------------- LEAN LOOP
class LeanQ:
    """The R Q-networks of a :class:`QNetwork` as plain batched tensor calls, runs first.

    The same function with the same parameters (the module's own ``Parameter`` objects), laid
    out ``[R, N, ...]``: the nres first layer is one ``embedding_bag`` over the stacked weights
    (as :class:`RunsLinear`), every further layer one ``baddbmm`` over the runs instead of a
    vmapped ``MultiAgentMLP`` call. Results agree with the module to float32 rounding. The lean
    loop acts with it; its gradient steps are :mod:`~neorl_torch.baselines.dqn_step`'s.

    Args:
        net (QNetwork): the networks; :meth:`clone` makes a target copy.
    """

    def __init__(self, net: QNetwork) -> None:
        self.net = net
        params = net.mlp.params
        self.layers = [
            (params[key]["weight"], params[key]["bias"])
            for key in sorted(params.keys(), key=int)
        ]
        self.first = (net.first.weight, net.first.bias) if net.first is not None else None
        R = net.mlp.n_agents
        self.runs = torch.arange(R).view(R, 1, 1)

    def parameters(self) -> list[torch.Tensor]:
        """The tensors the networks are made of, in a fixed order."""
        flat = [t for layer in self.layers for t in layer]
        return (list(self.first) if self.first is not None else []) + flat

    def first_layer(self, weight: torch.Tensor, bias: torch.Tensor, x: Any) -> torch.Tensor:
        """The nres first layer's pre-activations [R, N, H] of (index, value) [R, N, n]."""
        index, value = x
        R, D, H = weight.shape
        flat = (index + self.runs * D).reshape(-1, index.shape[-1])
        out = nn.functional.embedding_bag(
            flat, weight.view(R * D, H), per_sample_weights=value.reshape(flat.shape), mode="sum"
        )
        return out.view(R, -1, H).add_(bias.unsqueeze(1))  # in place: a fresh tensor

    def forward(self, params: list[torch.Tensor], x: Any, first: torch.Tensor | None = None
                ) -> torch.Tensor:
        """Action values [R, N, A]; x is (index, value) [R, N, n] (nres) or inputs [R, N, D].

        ``first`` (nres) stands in for the first layer's pre-activations (then ``x`` is not
        read), when the caller computed them already (the lean loop's acting:
        :meth:`~neorl_torch.baselines.dqn_step.FusedLearner.first_layer`).
        """
        i = 0
        if self.first is not None:
            # In place where the input is a fresh tensor no backward reads (not the caller's).
            x = torch.relu(first) if first is not None else torch.relu_(
                self.first_layer(*params[:2], x))
            i = 2
        layers = len(self.layers)
        for n in range(layers):
            weight, bias = params[i + 2 * n], params[i + 2 * n + 1]
            x = torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))
            if n < layers - 1:
                x = torch.relu_(x)
        return dueling_q(x) if self.net.dueling else x


#: Options the lean loop does not have: a chunk with one of them on runs the torchrl loop.
LEAN_MISSING = ("prioritized", "linear_skip")


class LeanFallbackWarning(UserWarning):
    """A DQN chunk on WaterWorld's CPU runs the torchrl loop: the lean loop lacks an option."""


def _lean_supported(request: ChunkRequest, args: Args) -> bool:
    """Whether the lean loop runs the chunk; where only an option keeps it out, say so."""
    if request.task != "waterworld" or args.observation not in ("nres", "vector"):
        return False
    missing = [name for name in LEAN_MISSING if getattr(args, name)]
    if missing:
        import warnings

        warnings.warn(
            f"{request.arm}: the lean DQN loop has no {' or '.join(missing)}; this chunk runs "
            "the torchrl loop (the reference; several times slower)",
            LeanFallbackWarning, stacklevel=3)
        return False
    return True


def _run_lean(request: ChunkRequest, args: Args) -> ArmResult:
    """:func:`run` on the WaterWorld engine directly, with plain tensors (vector and nres).

    The same algorithm, hyperparameters and random streams as the Collector loop: decisions every
    ``action_repeat`` steps, epsilon from the same counter-based draws, transitions per decision
    with the discounted reward, a replay ring of ``[N, R]`` items sampled with the same generator,
    double-DQN targets with the Huber loss, Adam and soft (or hard) target updates. What differs is
    the plumbing: no TensorDicts, the NRES inputs computed once per sample by a compiled kernel
    instead of once per network call, acting on batched matmuls (:class:`LeanQ`), and the
    gradient steps due after a batch made in one compiled pass, run by run
    (:func:`~neorl_torch.baselines.dqn_step.learn_steps`: each run's forward, backward, Adam and
    target updates while its tensors are in cache). Results agree with the Collector loop's in
    distribution (float32 rounding makes runs drift apart), not bit for bit.
    """
    from neorl_torch.train import _lean_kernels

    world, R = request.world, len(request.run_ids)
    T = steps_per_batch(BATCH_SECONDS, world.steps_per_second)
    repeat = args.action_repeat
    steps_total = total_steps(request.minutes, world.steps_per_second, T)
    steps_per_minute = 60 * world.steps_per_second
    env = make_env(request)
    engine = env.engine
    actor = make_q_network(args, world, request.run_ids, request.seed)
    torch.manual_seed(torch_seed(request.seed, "dqn"))
    net = next(m for m in actor.modules() if isinstance(m, QNetwork))
    lean = LeanQ(net)
    online = lean.parameters()
    target = [p.detach().clone() for p in online]
    learner = FusedLearner(online, target, args.observation == "nres",
                           args.first_layer == "lazy", args.batch_size, args.lr,
                           args.tau if args.target_every <= 0 else 0.0,
                           max(args.target_every, 0), args.gamma**(repeat * args.n_step),
                           args.double_dqn, args.dueling)
    explore = EpsilonGreedy(request.seed, request.run_ids)
    explore.calls = 1  # the Collector's probe call of the policy drew once
    discounts = args.gamma ** torch.arange(repeat, dtype=torch.float32)
    capacity = min(args.buffer_size, steps_total // repeat)
    D_obs = world.observation_size
    obs_store = torch.zeros(capacity, R, D_obs)
    next_store = torch.zeros(capacity, R, D_obs)
    action_store = torch.zeros(capacity, R, dtype=torch.long)
    reward_store = torch.zeros(capacity, R)
    stored, cursor = 0, 0
    generator = torch.Generator().manual_seed(torch_seed(request.seed, "dqn-replay"))
    qin = net.input
    pc, ovc = qin.nres.pc.navigation_map, qin.nres.ovc.navigation_map
    tables = (pc.lo.numpy(), pc._span.numpy(), ovc.lo.numpy(), ovc._span.numpy(),
              np.array(pc.resolutions, dtype=np.float64),
              np.array(pc.resolutions, dtype=np.int64), pc.offsets.numpy().astype(np.int64),
              qin.nres.features_per_stream)
    C = world.num_creeps
    n_active = (1 + C) * pc.num_resolutions
    # The kernel writes one OVC block per creep slot; a shared block moves them all onto the first
    slot_shift = np.repeat(np.arange(1 + C) - 1, pc.num_resolutions).clip(0) * \
        qin.nres.features_per_stream if args.share_ovc else None

    def inputs(obs: torch.Tensor) -> Any:
        """Network input of observations [R, N, D_obs]."""
        if args.observation == "vector":
            return obs * qin.scale
        flat = obs.reshape(-1, D_obs).numpy()
        index = np.empty((flat.shape[0], n_active), dtype=np.int64)
        value = np.empty((flat.shape[0], n_active), dtype=np.float32)
        _lean_kernels.nres_sparse(flat, C, *tables, index, value)
        if slot_shift is not None:
            index -= slot_shift
        shape = (*obs.shape[:2], n_active)
        return torch.from_numpy(index).view(shape), torch.from_numpy(value).view(shape)

    recorder = Recorder.for_chunk(request, {name: getattr(args, name) for name in PARAMS})
    logged = recorder.logger is not None
    engine.reset()
    obs = torch.from_numpy(engine.observation())  # [R, D_obs]
    rewards = torch.zeros(R, T)
    caught = torch.zeros(R, T, C, dtype=torch.bool)
    contact_kind = torch.zeros(R, T, C, dtype=torch.long)
    decision_obs = torch.zeros(T // repeat + 1, R, D_obs)
    decision_actions = torch.zeros(T // repeat, R, dtype=torch.long)
    step, updates_due, updates = 0, 0.0, 0
    n = args.n_step  # decisions waiting for their n-step returns (AlgoLogic below)
    pending_obs, pending_actions = torch.zeros(0, R, D_obs), torch.zeros(0, R, dtype=torch.long)
    pending_next, pending_reward = torch.zeros(0, R, D_obs), torch.zeros(R, 0)
    recorder.start()
    while step < steps_total:
        explore.eps = linear_schedule(
            args.epsilon_start, args.epsilon_end, args.epsilon_minutes * steps_per_minute, step
        )
        chosen = []
        for t in range(T):
            if t % repeat == 0:  # a decision: greedy on the online networks, then epsilon
                d = t // repeat
                decision_obs[d] = obs
                with torch.no_grad():
                    x = inputs(obs.unsqueeze(1))
                    first = learner.first_layer(x) if learner.sparse else None
                    q = lean.forward(online, x, first).squeeze(1)  # [R, A]
                value, greedy = q.max(dim=-1)
                chosen.append(value)
                u = uniform(explore.keys, explore.calls, 2).to(torch.float32)
                explore.calls += 1
                random_action = (u[:, 1] * explore.num_actions).long().clamp_(
                    max=explore.num_actions - 1
                )
                action = torch.where(u[:, 0] < explore.eps, random_action, greedy)
                decision_actions[d] = action
                action_np = action.numpy()
            events = engine._step_compiled(action_np)
            rewards[:, t] = torch.from_numpy(events.reward.astype(np.float32))
            caught[:, t] = torch.from_numpy(events.caught)
            contact_kind[:, t] = torch.from_numpy(events.contact_kind)
            obs = torch.from_numpy(engine.observation())
        decision_obs[-1] = obs

        # ALGO LOGIC: store one transition per decision; the learner's reward may be hidden
        learner_reward = rewards
        if args.reward_after_minutes is not None:
            hidden_steps = args.reward_after_minutes * steps_per_minute - step
            if hidden_steps > 0:
                learner_reward = rewards * (torch.arange(T) >= hidden_steps).to(torch.float32)
        decision_reward = (learner_reward.view(R, T // repeat, repeat) * discounts).sum(-1)
        states, next_states, actions, returns = decision_obs[:-1], decision_obs[1:], \
            decision_actions, decision_reward
        if n > 1:  # n-step transitions; the last n - 1 decisions wait for the next batch's
            all_obs = torch.cat([pending_obs, decision_obs])  # [P + M + 1, R, D_obs]
            all_actions = torch.cat([pending_actions, decision_actions])
            all_reward = torch.cat([pending_reward, decision_reward], 1)  # [R, P + M]
            M = all_actions.shape[0]
            keep = min(n - 1, M)
            pending_obs, pending_actions = all_obs[M - keep:M], all_actions[M - keep:]
            pending_next, pending_reward = all_obs[M - keep + 1:M + 1], all_reward[:, M - keep:]
            width = max(M - n + 1, 0)
            states, next_states = all_obs[:width], all_obs[n:n + width]
            actions = all_actions[:width]
            returns = n_step_returns(all_reward, n, args.gamma**repeat)[0] if width else None
        for d in range(actions.shape[0]):
            if cursor < capacity:
                obs_store[cursor] = states[d]
                next_store[cursor] = next_states[d]
                action_store[cursor] = actions[d]
                reward_store[cursor] = returns[:, d]
            stored = min(stored + 1, capacity)
            cursor = (cursor + 1) % capacity if capacity else 0
        step += T

        # ALGO LOGIC: gradient steps, each on a minibatch [batch_size, R]
        td_loss, abs_td = [], []
        if step >= args.learning_starts:
            updates_due += T / args.train_every
            K = int(updates_due)  # the gradient steps due, made in one call (run by run)
            updates_due -= K
            if K:
                N = args.batch_size
                index = torch.randint(0, stored, (K, N), generator=generator)
                states = inputs(torch.cat([obs_store[index], next_store[index]], 1)
                                .permute(0, 2, 1, 3).reshape(K * R, 2 * N, D_obs))
                if args.observation == "nres":
                    states = tuple(t.view(K, R, 2 * N, -1) for t in states)
                else:
                    states = states.view(K, R, 2 * N, -1)
                sums = learner.learn(states, action_store[index].transpose(1, 2),
                                     reward_store[index].transpose(1, 2))
                updates += K
                if logged:
                    means = sums.sum(1) / (R * N)  # [K, 2]
                    td_loss.extend(means[:, 0].tolist())
                    abs_td.extend(means[:, 1].tolist())

        # TRY NOT TO MODIFY: bins of the true game reward, progress, TensorBoard
        losses = None
        if logged:  # the learner's figures only where a log takes them
            losses = {"q_values": torch.stack(chosen).mean().item(),
                      "charts/epsilon": explore.eps}
            if td_loss:
                losses.update(td_loss=sum(td_loss) / len(td_loss),
                              abs_td_error=sum(abs_td) / len(abs_td))
        green = (caught & (contact_kind == KIND_GREEN)).sum(-1).numpy()
        red = (caught & (contact_kind == KIND_RED)).sum(-1).numpy()
        recorder.record_outcome(rewards.numpy().astype(np.float64), green, red, losses=losses,
                                learner_reward=learner_reward)
    learner.sync()  # the target network whole, as eager updates would have left it
    saved = None
    if request.save_agents:  # the policy the Collector loop would have: at a decision step
        policy = ActionRepeat(TensorDictSequential(actor, explore), repeat)
        policy.calls = step  # as the Collector loop's after restart(): the next step decides
        named = dict(actor.named_parameters())
        by_id = {id(p): t for p, t in zip(online, target, strict=True)}
        replay = None
        if request.save_replay and stored:
            order = torch.arange(stored) if stored < capacity else \
                torch.cat([torch.arange(cursor, stored), torch.arange(cursor)])
            none = torch.zeros(R, stored, dtype=torch.bool)
            replay = {"replay.state": obs_store[order].transpose(0, 1),
                      "replay.action": action_store[order].T,
                      "replay.next_state": next_store[order].transpose(0, 1),
                      "replay.reward": reward_store[order].T,
                      "replay.done": none, "replay.terminated": none}
            if pending_actions.shape[0]:  # n-step decisions still waiting, as DQNLearner's
                waiting = torch.zeros(R, pending_actions.shape[0], dtype=torch.bool)
                replay.update({"pending.state": pending_obs.transpose(0, 1),
                               "pending.action": pending_actions.T,
                               "pending.next_state": pending_next.transpose(0, 1),
                               "pending.reward": pending_reward, "pending.done": waiting,
                               "pending.terminated": waiting})
        state = learner_state(actor, {n: by_id[id(p)] for n, p in named.items()},
                              learner.optimizer(), updates, updates_due, generator, 0, replay)
        saved = dqn_payloads(policy, explore, saved_config(request), request.run_ids, step,
                             state)
    return recorder.result(saved)


# ---------------------------------------------------------------------------- SAVED AGENTS
def saved_config(request: ChunkRequest) -> dict[str, Any]:
    """The JSON-able config of a DQN arm's saved agents (:mod:`neorl_torch.train.agent_file`)."""
    import dataclasses

    return {"kind": "dqn", "arm": request.arm, "task": request.task, "params": request.params,
            "world": dataclasses.asdict(request.world), "seed": int(request.seed),
            "minutes": float(request.minutes)}


def dqn_payloads(policy: ActionRepeat, explore: EpsilonGreedy, config: dict[str, Any],
                 run_ids: list[int], steps: int,
                 learner: tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]] | None = None,
                 ) -> list[dict[str, Any]]:
    """One saved-agent payload per run: its Q-network, exploration and learner state.

    Args:
        policy (ActionRepeat): the acting policy (the Q-networks and the held decision).
        explore (EpsilonGreedy): its exploration (epsilon and the draws made).
        config (dict): the saved config (:func:`saved_config`).
        run_ids (list[int]): the runs, in batch order.
        steps (int): game steps learned.
        learner: :meth:`DQNLearner.saved_state` (or the lean loop's the same): per-run tensors
            [R, ...] (target networks, Adam's moments, optionally the replay) and the shared
            counters; None saves an agent that acts only.
    """
    from neorl_torch.train.agent_file import make_payload

    actor = policy.policy[0]
    params = {name: p.detach() for name, p in actor.named_parameters()}
    held = {} if policy._held is None else {
        f"held.{k}": policy._held.get(k) for k in (keys.ACTION, "action_value",
                                                   "chosen_action_value")
    }
    per_run, learner_shared = learner if learner is not None else ({}, {})
    shared = {"epsilon": torch.tensor(float(explore.eps), dtype=torch.float64),
              "explore_calls": torch.tensor(explore.calls),
              "repeat_calls": torch.tensor(policy.calls), **learner_shared}
    per_run = {**params, **held, **per_run}
    return [make_payload(config, run, steps, {k: v[r] for k, v in per_run.items()}, shared)
            for r, run in enumerate(run_ids)]


class SavedDQN(SavedAgent):
    """Saved DQN runs: their Q-networks, epsilon-greedy at the epsilon they ended with.

    They keep learning (``can_learn``) when the file holds the learner's state (format
    version 2: target networks, Adam's moments, counters, optionally the replay), as the
    Collector loop does (:class:`DQNLearner`) with epsilon going on along its schedule; a
    version-1 file holds the Q-networks only, and its agents act without learning.
    Without a saved replay the learner fills a new one and waits ``learning_starts`` game
    steps before its first gradient step, as at the start of training.
    """

    def build(self, state: dict[str, torch.Tensor], shared: dict[str, torch.Tensor]) -> Any:
        """Q-networks of the saved config with the saved weights; exploration where it was."""
        args = Args(**self.config["params"])
        actor = make_q_network(args, self.world(), self.run_ids, self.config["seed"])
        params = dict(actor.named_parameters())
        held = {k: v for k, v in state.items() if k.startswith("held.")}
        replay = {k: v for k, v in state.items() if k.startswith((REPLAY, PENDING))}
        expected = {k: p.detach() for k, p in params.items()}
        self.can_learn = any(k.startswith("target.") for k in state)
        if self.can_learn:
            for name, p in params.items():
                for prefix in ("target.", "adam.exp_avg.", "adam.exp_avg_sq."):
                    expected[prefix + name] = p.detach()
            if args.prioritized:
                expected["per.max_priority"] = torch.ones(self.num_runs, dtype=torch.float64)
        self.fit(expected, {k: v for k, v in state.items() if k not in held and k not in replay})
        pending = {k: v for k, v in replay.items() if k.startswith(PENDING)}
        replay = {k: v for k, v in replay.items() if k.startswith(REPLAY)}
        self.has_replay = bool(replay)
        if replay:
            _check_replay(self.paths[0], replay, state, args)
        if pending:
            _check_replay(self.paths[0], {REPLAY + k[len(PENDING):]: v
                                          for k, v in pending.items()}, state, args, False)
        with torch.no_grad():
            for name, p in params.items():
                p.copy_(state[name])
        actor.to(self.device)
        explore = EpsilonGreedy(self.config["seed"], self.run_ids)
        explore.eps = float(shared["epsilon"])
        explore.calls = int(shared["explore_calls"])
        policy = ActionRepeat(TensorDictSequential(actor, explore), args.action_repeat)
        policy.calls = int(shared["repeat_calls"])
        if held:
            policy._held = TensorDict(
                {k[len("held."):]: v for k, v in held.items()}, batch_size=[self.num_runs]
            )
        self.network = actor.module[0].module
        self.observation_key = PIXELS if args.observation == "pixels" else keys.OBSERVATION
        self.args, self.explore, self.learner = args, explore, None
        self.learning = self.can_learn
        self._step, self._pending = self.steps, None
        if self.can_learn:
            world = self.world()
            self.learner = DQNLearner(
                args, actor, replay_capacity(args, self.config["minutes"], world),
                self.config["seed"], self.task == "watermaze", self.device,
                world.steps_per_second, self.run_ids,
            )
            self.learner.load_state({k: v.to(self.device) for k, v in state.items()}, shared,
                                    self.steps)
        return policy

    def learn(self, batch: TensorDictBase) -> None:
        """Learn from steps [R, T] this policy acted (a collector batch, or fewer steps).

        Whole decisions only: the steps before the batch's first decision step are left out
        (after a collector's probe call) and those of an unfinished decision wait for the next
        batch. Epsilon follows the run's schedule on from the saved game step.
        """
        if not self.learning or self.learner is None:
            return
        repeat = self.args.action_repeat
        batch = batch.select(*self.learner.batch_keys)
        if self._pending is None:  # the ActionRepeat call of the batch's first step
            first_call = self.policy.calls - batch.shape[1]
            batch = batch[:, (-first_call) % repeat:]
        else:
            batch = torch.cat([self._pending, batch], dim=1)
        whole = batch.shape[1] // repeat * repeat
        self._pending = batch[:, whole:] if whole < batch.shape[1] else None
        if whole == 0:
            return
        self.learner.learn(batch[:, :whole], self._step)
        self._step += whole
        a = self.args
        self.explore.eps = linear_schedule(
            a.epsilon_start, a.epsilon_end,
            a.epsilon_minutes * 60 * self.world().steps_per_second, self._step,
        )

    @torch.no_grad()
    def values_at(self, run: int, states: TensorDictBase) -> torch.Tensor:
        """Run ``run``'s action values [N, A] at N states (its Q-network's output)."""
        x = states.get(self.observation_key)
        N, R = x.shape[0], self.num_runs
        x = x.unsqueeze(1).expand(N, R, *x.shape[1:]).to(self.device)
        return self.network(x)[:, run].cpu()


if __name__ == "__main__":
    main()
