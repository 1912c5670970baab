"""DQN (Mnih et al. 2015), the reference: torchrl's Collector, ``DQNLoss`` and ``ReplayBuffer``.

One chunk runs R independent agents, each its own Q-network, target network, replay data and
exploration, in its own world. Read top to bottom: the env (:func:`make_env`), the R
Q-networks as one torchrl actor (:func:`make_q_network`), the learner (:class:`DQNLearner`: the
replay, the loss, target updates, Adam) and the loop (:func:`run_reference`), in CleanRL's
layout ("ALGO LOGIC" is the algorithm, "TRY NOT TO MODIFY" the bookkeeping).

How a run acts is :mod:`~neorl_torch.baselines.dqn_policy`, what it stores
:mod:`~neorl_torch.baselines.dqn_transitions`, its parameters
:mod:`~neorl_torch.baselines.dqn_config`; the arm as a whole, its inputs and defaults:
:mod:`neorl_torch.baselines.dqn`. On WaterWorld's CPU the compiled twin
(:mod:`~neorl_torch.baselines.dqn_lean`) runs the same algorithm faster.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn

from neorl_torch import keys
from neorl_torch.baselines.common import torch_seed
from neorl_torch.baselines.dqn_config import PARAMS, Args
from neorl_torch.baselines.dqn_lazy import sparse_adam_rows
from neorl_torch.baselines.dqn_networks import PixelQNetwork, QNetwork
from neorl_torch.baselines.dqn_policy import ActionRepeat, EpsilonGreedy, linear_schedule
from neorl_torch.baselines.dqn_replay import RunPriorities
from neorl_torch.baselines.dqn_transitions import decisions, n_step_returns, replay_capacity
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.envs.watermaze import PIXELS, REACHED, WaterMazeConfig, WaterMazeTorchEnv
from neorl_torch.train.chunks import ArmResult, ChunkRequest
from neorl_torch.train.clock import steps_per_batch, total_steps
from neorl_torch.train.recorder import BATCH_SECONDS, Recorder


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


class DQNLearner:
    """The learning half of the Collector loop: the replay, ``DQNLoss``, target updates, Adam.

    :meth:`learn` takes a collector batch [R, T] whose first step is a decision: it stores one
    transition per decision and makes the gradient steps due. The Collector loop learns through
    it, and so does a saved agent that keeps learning
    (:class:`~neorl_torch.baselines.dqn_saved.SavedDQN`): its state (target networks, Adam's
    moments, the counters and optionally the replay) is what an agent file keeps
    (:meth:`saved_state`, :meth:`load_state`).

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

        The entries are :func:`~neorl_torch.baselines.dqn_saved.learner_saved_state`'s.
        """
        from neorl_torch.baselines.dqn_saved import learner_saved_state

        return learner_saved_state(self, replay)

    def _replay_items(self) -> dict[str, torch.Tensor]:
        """The replay's items [R, n, ...], oldest first (the ``replay.*`` entries)."""
        from neorl_torch.baselines.dqn_saved import learner_replay_items

        return learner_replay_items(self)

    def load_state(self, state: dict[str, torch.Tensor], shared: dict[str, torch.Tensor],
                   steps: int) -> None:
        """Load :meth:`saved_state` (runs stacked); without a replay it starts empty again."""
        from neorl_torch.baselines.dqn_saved import load_learner_state

        load_learner_state(self, state, shared, steps)


# ---------------------------------------------------------------------------- LOOP
def run_reference(request: ChunkRequest, args: Args) -> ArmResult:
    """Run a chunk of R = len(run_ids) independent DQN agents for ``request.minutes``.

    torchrl's Collector acts (Q-networks, epsilon-greedy, frame skip) in the R worlds; after
    every 0.2 s batch :class:`DQNLearner` stores one transition per decision and makes the
    gradient steps due. ``args`` are the checked parameters of the request
    (:func:`~neorl_torch.baselines.dqn_config.validate_dqn`).
    """
    from torchrl.collectors import Collector

    maze = request.task == "watermaze"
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
        from neorl_torch.baselines.dqn_saved import dqn_payloads, saved_config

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


def _device(name: str | None) -> torch.device:
    """The chunk's torch device (the CPU unless asked), checked."""
    from neorl_torch.agent.ovf import check_device
    from neorl_torch.config import ConfigError

    try:
        return check_device(name or "cpu")
    except ValueError as error:
        raise ConfigError(f"--device / device: {error}") from None
