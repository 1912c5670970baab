# PPO baseline on the batched WaterWorld (and water maze) with torchrl: R independent agents.
"""PPO (Schulman et al. 2017) with GAE, R independent runs batched as one torchrl pipeline.

Arm kind ``ppo``. Every run is its own agent: its own policy and value networks, Adam state,
minibatch draws and action draws, in its own world. The R networks of each kind are one
:class:`~neorl_torch.baselines.dqn_networks.QNetwork` (or ``PixelQNetwork`` on the water maze),
DQN's networks with 4 policy logits or 1 state value as outputs: parameters stacked ``[R, ...]``,
one vmapped call ``[R, D] -> [R, 4]`` when acting and ``[M, R, D] -> [M, R, 4]`` when learning.

The loop (CleanRL's ``ppo.py`` and SB3's PPO, adapted to a continuing task):

1. act for ``rollout_steps`` game steps per run (a decision every ``action_repeat`` steps, the
   action drawn from the policy's categorical distribution with a counter-based uniform per run,
   :mod:`neorl_torch.agent.random`), one transition per decision with its reward discounted
   over the held steps (as DQN, :func:`~neorl_torch.baselines.dqn.decisions`);
2. GAE (torchrl ``GAE``, gamma^action_repeat per decision, lambda ``gae_lambda``). WaterWorld
   never ends (a time-budgeted continuing task): no transition is done, so the advantages and
   value targets bootstrap across rollout boundaries from the value of the state the rollout
   stopped in. On the water maze reaching the platform ends a trial (terminal: no bootstrap);
   a timeout bootstraps from the image where the agent arrived, as for DQN;
3. ``epochs`` passes over the rollout, each in ``minibatches`` minibatches: torchrl
   ``ClipPPOLoss`` (clip ``clip``, entropy ``entropy_coef``, squared-error value loss
   ``value_coef``), Adam (eps 1e-5), gradient norm clipped at ``max_grad_norm``.

Nothing couples the runs: each run's minibatch indices are its own permutation (from its own
counter stream), its advantages are normalised over its own minibatch, the losses
(``reduction="none"``, [M, R]) are averaged over samples and *summed* over runs (so each run's
gradient is the one it would have alone), and each run's gradient is clipped by its own norm
(:func:`clip_grad_norm_per_run`). Run r gives the same actions, rewards and weights alone or in a
chunk (``tests/baselines/test_ppo.py`` checks the bits).

Observations as DQN's (``observation``): ``vector`` and ``nres`` on WaterWorld (``share_ovc``:
nres with one OVC block shared by every creep slot, 754 inputs, as linear Q, instead of one
block per slot, 1508), ``pixels`` on the water maze. Defaults, their tuning and speed:
docs/ppo.md. The runs-first networks and the per-run clipping are
:mod:`~neorl_torch.baselines.runs_first`; saved agents :mod:`~neorl_torch.baselines.ppo_saved`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential

from neorl_torch import keys
from neorl_torch.agent.random import run_keys, uniform
from neorl_torch.baselines.common import (
    CommonArgs,
    algorithm_fields,
    args_from_request,
    param,
    params_from_dict,
    parse_args,
    run_script,
)
from neorl_torch.baselines.dqn_config import ACTION_REPEATS, check_observation
from neorl_torch.baselines.dqn_networks import PixelQNetwork, QNetwork
from neorl_torch.baselines.dqn_policy import ActionRepeat
from neorl_torch.baselines.dqn_transitions import decisions
from neorl_torch.baselines.runs_first import RunsFirst, clip_grad_norm_per_run
from neorl_torch.envs.watermaze import PIXELS, REACHED
from neorl_torch.train.chunks import ArmResult, ChunkRequest
from neorl_torch.train.clock import steps_per_batch, total_steps
from neorl_torch.train.recorder import BATCH_SECONDS, Recorder

OBSERVATIONS = ("vector", "nres", "pixels")
LOGITS, LOG_PROB, VALUE = "logits", "action_log_prob", "state_value"
#: Game steps of a 0.2 s collector batch (50 steps/s): a rollout is a whole number of them.
BATCH_STEPS = 10


@dataclass
class Args(CommonArgs):
    """PPO parameters; the algorithm fields are the ``ppo`` arm's ``params``."""

    # Common arguments: CommonArgs' (runs, minutes, seed, threads, tb_dir, task)

    # Algorithm specific arguments
    observation: str = param("vector", choices=OBSERVATIONS)
    """network input: vector or nres on WaterWorld, pixels on the water maze (as DQN's)"""
    share_ovc: bool = param(False)
    """nres: one OVC block shared by every creep slot (754 inputs) instead of one per slot (1508)"""
    hidden: int = param(64, low=1)
    """units per hidden layer (vector, nres), of the policy and of the value network each"""
    depth: int = param(2, low=1)
    """hidden layers (vector, nres)"""
    conv_channels: int = param(8, low=1)
    """pixels: channels of the first convolution (the second has twice as many)"""
    conv_hidden: int = param(64, low=1)
    """pixels: units of the fully connected layer after the convolutions"""
    lr: float = param(1e-3, low=0, low_open=True)
    """Adam learning rate (eps 1e-5, as CleanRL; CleanRL's 2.5e-4 and SB3's 3e-4 learned less
    in 5 game minutes, docs/ppo.md)"""
    gamma: float = param(0.99, low=0, high=1, high_open=True)
    """discount factor (per game step; gamma^action_repeat per decision)"""
    gae_lambda: float = param(0.95, low=0, high=1)
    """GAE's lambda"""
    rollout_steps: int = param(640, low=BATCH_STEPS)
    """game steps per run between two updates (a multiple of the 10 steps of a 0.2 s batch);
    rollout_steps / action_repeat decisions per run"""
    epochs: int = param(4, low=1)
    """passes over each rollout"""
    minibatches: int = param(4, low=1)
    """minibatches per pass; each holds rollout_steps / action_repeat / minibatches decisions
    of every run"""
    clip: float = param(0.2, low=0, low_open=True)
    """PPO's clip range of the probability ratio"""
    entropy_coef: float = param(0.01, low=0)
    """weight of the entropy bonus"""
    value_coef: float = param(0.5, low=0)
    """weight of the value loss (squared error)"""
    max_grad_norm: float = param(0.5, low=0, low_open=True)
    """each run's gradient is scaled to at most this norm (its own norm, not the chunk's)"""
    normalize_advantage: bool = param(True)
    """standardise the advantages per run and minibatch"""
    action_repeat: int = param(5, choices=ACTION_REPEATS,
                               why=f"a divisor of the {BATCH_STEPS} game steps of a batch")
    """game steps each decision is held for (a divisor of the 10 game steps of a batch)"""
    reward_after_minutes: float | None = param(None, low=0)
    """the learner sees reward 0 before this game minute (latent learning); none: always"""


PARAMS = algorithm_fields(Args)


def validate_ppo(params: dict[str, Any], where: str, task: str = "waterworld") -> Args:
    """Check a PPO arm's parameters (the algorithm fields of :class:`Args`) against its task.

    Returns:
        Args: the typed parameters (the common fields at their defaults).

    Raises:
        ConfigError: naming the bad key, its value and what is allowed.
    """
    from neorl_torch.config import ConfigError

    args = params_from_dict(Args, params, where)
    rollout, repeat = args.rollout_steps, args.action_repeat
    if rollout % BATCH_STEPS:
        raise ConfigError(f"{where}.rollout_steps must be a multiple of the {BATCH_STEPS} game "
                          f"steps of a 0.2 s batch, got {rollout!r}")
    per_minibatch, rest = divmod(rollout // repeat, args.minibatches)
    if rest or per_minibatch < 2:
        raise ConfigError(
            f"{where}.minibatches must divide the rollout's {rollout // repeat} decisions "
            f"(rollout_steps / action_repeat) into minibatches of at least 2, got "
            f"{args.minibatches!r}")
    check_observation(task, args.observation, where)
    return args


# ---------------------------------------------------------------------------- NETWORKS
def make_networks(args: Args, world: Any, run_ids: list[int], seed: int
                  ) -> tuple[TensorDictModule, TensorDictModule]:
    """R policy and R value networks, run r's initial weights from (seed, r).

    The policy maps the observation to ``logits`` [.., R, 4], the value network to
    ``state_value`` [.., R, 1].

    The policy's last layer starts 100 times smaller than nn.Linear's default (CleanRL's
    policy head, orthogonal with gain 0.01): every run starts near the uniform policy.
    """
    def net(outputs: int, purpose: str) -> torch.nn.Module:
        if args.observation == "pixels":
            return PixelQNetwork(args.conv_channels, args.conv_hidden, world, run_ids, seed,
                                 outputs=outputs, purpose=purpose)
        return QNetwork(args.observation, args.hidden, args.depth, world, run_ids, seed,
                        outputs=outputs, purpose=purpose, share_ovc=args.share_ovc)

    obs_key = PIXELS if args.observation == "pixels" else keys.OBSERVATION
    policy_net, value_net = net(4, "ppo-policy"), net(1, "ppo-value")
    with torch.no_grad():
        last = list(policy_net.mlp.params.values())[-1]  # [R, 4, H] and [R, 4]
        last["weight"].mul_(0.01)
        last["bias"].mul_(0.01)
    return (TensorDictModule(RunsFirst(policy_net), in_keys=[obs_key], out_keys=[LOGITS]),
            TensorDictModule(RunsFirst(value_net), in_keys=[obs_key], out_keys=[VALUE]))


class CategoricalDraw(TensorDictModuleBase):
    """Draw each run's action from ``softmax(logits)`` with its own counter-based uniform.

    Inverse CDF: action = the number of cumulative probabilities below u, u from
    (seed, run id, draw counter), so a run acts the same in any chunk (a ``Categorical.sample``
    would read the global generator). Greedy (the most likely action) under torchrl's
    DETERMINISTIC or MODE exploration type. Writes ``action`` [R] and its ``action_log_prob``.
    """

    in_keys = [LOGITS]  # noqa: RUF012
    out_keys = [keys.ACTION, LOG_PROB]  # noqa: RUF012

    def __init__(self, seed: int, run_ids: list[int]) -> None:
        super().__init__()
        self.keys = run_keys(seed, run_ids, "ppo-act")
        self.calls = 0

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        """Write ``action`` and ``action_log_prob`` [R] from ``logits`` [R, A]."""
        from torchrl.envs.utils import ExplorationType, exploration_type

        logits = td.get(LOGITS)  # [R, A]
        dist = torch.distributions.Categorical(logits=logits)
        if exploration_type() in (ExplorationType.DETERMINISTIC, ExplorationType.MODE):
            action = logits.argmax(-1)
        else:
            u = uniform(self.keys, self.calls, 1).to(logits.dtype)  # [R, 1]
            self.calls += 1
            cdf = dist.probs.cumsum(-1)[..., :-1]  # [R, A - 1]
            action = (u >= cdf).sum(-1)
        td.set(keys.ACTION, action)
        td.set(LOG_PROB, dist.log_prob(action))
        return td


def make_gae(gamma: float, lmbda: float, value: TensorDictModule) -> Any:
    """The ``GAE`` of torchrl on rollouts laid out [L, R] (time first), ``gamma`` per decision.

    No transition of WaterWorld is done, so the last decision of a rollout bootstraps from the
    value of the state it arrived in: ``A_t = delta_t + gamma lambda A_{t+1}`` with
    ``delta_t = r_t + gamma V(s_{t+1}) - V(s_t)``, ``A_{L-1} = delta_{L-1}``.
    """
    from torchrl.objectives.value import GAE

    return GAE(gamma=gamma, lmbda=lmbda, value_network=value, time_dim=0, deactivate_vmap=True)


# ---------------------------------------------------------------------------- LEARNER
class PPOLearner:
    """Rollouts, GAE and the clipped PPO updates of R runs.

    :meth:`observe` takes each collector batch [R, T] (its first step a decision) and, once
    a rollout is complete, updates the networks in place.

    Args:
        args (Args): the hyperparameters.
        policy, value: the networks of :func:`make_networks`.
        seed (int), run_ids (list[int]): the runs' random streams (minibatch draws).
        maze (bool): the water maze (terminal reaches).
        steps_per_second (int): the game clock (the hidden reward's).
    """

    def __init__(self, args: Args, policy: TensorDictModule, value: TensorDictModule, seed: int,
                 run_ids: list[int], maze: bool, steps_per_second: int) -> None:
        from torchrl.modules import ProbabilisticActor
        from torchrl.objectives import ClipPPOLoss

        self.args, self.maze, self.steps_per_second = args, maze, steps_per_second
        self.value = value
        self.obs_key = policy.in_keys[0]
        actor = ProbabilisticActor(policy, in_keys=[LOGITS], out_keys=[keys.ACTION],
                                   distribution_class=torch.distributions.Categorical)
        self.loss_module = ClipPPOLoss(
            actor, value, clip_epsilon=args.clip, entropy_coeff=args.entropy_coef,
            critic_coeff=args.value_coef, loss_critic_type="l2",  # SB3's value loss
            normalize_advantage=False,  # done here, per run (the loss's would pool the runs)
            reduction="none",  # [M, R]: reduced below so each run's gradient is its own
        )
        self.loss_module.set_keys(sample_log_prob=LOG_PROB)
        self.gae = make_gae(args.gamma**args.action_repeat, args.gae_lambda, value)
        self.params = [*policy.parameters(), *value.parameters()]  # each [R, ...]
        self.optimizer = torch.optim.Adam(self.params, lr=args.lr, eps=1e-5)
        self.keys = run_keys(seed, run_ids, "ppo-minibatch")
        self.runs = torch.arange(len(run_ids))
        self.draws = 0  # minibatch permutations drawn (one per epoch)
        self.updates = 0  # gradient steps made
        self.rollout: list[TensorDictBase] = []  # decisions [n, R] since the last update
        self.batch_keys = [self.obs_key, keys.ACTION, LOG_PROB, (keys.NEXT, self.obs_key),
                           (keys.NEXT, keys.REWARD), (keys.NEXT, keys.DONE),
                           (keys.NEXT, keys.TERMINATED)]
        if maze:
            self.batch_keys += [(keys.NEXT, REACHED), (keys.NEXT, keys.PRE_RESET, PIXELS)]

    def observe(self, batch: TensorDictBase, step: int
                ) -> tuple[torch.Tensor, dict[str, float] | None]:
        """Take the batch [R, T] of game steps ``step`` to ``step + T``; update when due.

        Returns the reward the learner saw [R, T, 1] and the update's figures (None when the
        rollout is not complete yet).
        """
        args, T = self.args, batch.shape[1]
        data = batch.select(*self.batch_keys)
        if self.maze:  # a reach ends the trial; a timeout bootstraps from where the agent was
            reached = data.get((keys.NEXT, REACHED)).unsqueeze(-1)
            data.set((keys.NEXT, keys.TERMINATED), reached)
            data.set((keys.NEXT, keys.DONE), reached)
            data.set((keys.NEXT, PIXELS), data.get((keys.NEXT, keys.PRE_RESET, PIXELS)))
            data = data.exclude((keys.NEXT, REACHED), (keys.NEXT, keys.PRE_RESET))
        if args.reward_after_minutes is not None:
            hidden = args.reward_after_minutes * 60 * self.steps_per_second - step
            if hidden > 0:
                seen = (torch.arange(T) >= hidden).to(torch.float32).view(1, T, 1)
                data.set((keys.NEXT, keys.REWARD), data.get((keys.NEXT, keys.REWARD)) * seen)
        learner_reward = data.get((keys.NEXT, keys.REWARD))
        self.rollout.append(decisions(data, args.action_repeat, args.gamma).transpose(0, 1))
        if sum(d.shape[0] for d in self.rollout) * args.action_repeat < args.rollout_steps:
            return learner_reward, None
        rollout = torch.cat(self.rollout, 0)  # [L, R], time first
        self.rollout = []
        return learner_reward, self.update(rollout)

    def update(self, rollout: TensorDictBase) -> dict[str, float]:
        """GAE on the rollout [L, R], then ``epochs`` x ``minibatches`` gradient steps."""
        args = self.args
        rollout.names = None  # time_dim=0 below, whatever the collector named
        with torch.no_grad():
            self.gae(rollout)  # advantage, value_target, state_value [L, R, 1]
        data = rollout.select(self.obs_key, keys.ACTION, LOG_PROB, "advantage", "value_target")
        L, R = data.shape
        M = L // args.minibatches
        sums: dict[str, float] = {}
        for _ in range(args.epochs):
            order = uniform(self.keys, self.draws, L).argsort(dim=1, stable=True)  # [R, L]
            self.draws += 1
            for j in range(args.minibatches):
                index = order[:, j * M:(j + 1) * M].T  # [M, R]: run r's own decisions
                minibatch = data[index, self.runs.expand(M, R)]
                if args.normalize_advantage:  # per run, over its minibatch (CleanRL's, per run)
                    adv = minibatch.get("advantage")
                    minibatch.set("advantage", (adv - adv.mean(0)) / (adv.std(0) + 1e-8))
                out = self.loss_module(minibatch)
                per_run = {k: out.get(k).reshape(M, R).mean(0)  # [R]
                           for k in ("loss_objective", "loss_critic", "loss_entropy")}
                self.optimizer.zero_grad()
                sum(per_run.values()).sum().backward()  # summed over runs: each run's own
                clip_grad_norm_per_run(self.params, args.max_grad_norm)
                self.optimizer.step()
                self.updates += 1
                for name, value in (("policy_loss", per_run["loss_objective"].mean()),
                                    ("value_loss", per_run["loss_critic"].mean()),
                                    ("entropy", out.get("entropy")),
                                    ("approx_kl", out.get("kl_approx")),
                                    ("clip_fraction", out.get("clip_fraction"))):
                    sums[name] = sums.get(name, 0.0) + float(value.detach())
        steps = args.epochs * args.minibatches
        figures = {name: total / steps for name, total in sums.items()}
        value, target = rollout.get(VALUE).squeeze(-1), rollout.get("value_target").squeeze(-1)
        explained = 1 - (target - value).var(0) / target.var(0).clamp_min(1e-12)  # [R]
        figures.update(value_estimate=value.mean().item(),
                       explained_variance=explained.mean().item())
        return figures

    # ------------------------------------------------------------------ saved state
    def saved_state(self) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Adam's moments per run and the shared counters (not the unfinished rollout).

        Per run: ``adam.exp_avg.<i>`` and ``adam.exp_avg_sq.<i>`` of parameter i of
        :attr:`params`; shared: ``adam.step``, ``draws``, ``updates``.
        """
        per_run, step = {}, torch.zeros(())
        for i, p in enumerate(self.params):
            state = self.optimizer.state.get(p, {})
            for moment in ("exp_avg", "exp_avg_sq"):
                per_run[f"adam.{moment}.{i}"] = state.get(moment, torch.zeros_like(p)).detach()
            step = state.get("step", step).detach().float().reshape(())
        return per_run, {"adam.step": step, "draws": torch.tensor(self.draws),
                         "updates": torch.tensor(self.updates)}

    def load_state(self, state: dict[str, torch.Tensor], shared: dict[str, torch.Tensor]
                   ) -> None:
        """Load :meth:`saved_state` (runs stacked)."""
        if float(shared["adam.step"]) > 0:
            for i, p in enumerate(self.params):
                self.optimizer.state[p] = {
                    "step": shared["adam.step"].clone(),
                    "exp_avg": state[f"adam.exp_avg.{i}"].clone(),
                    "exp_avg_sq": state[f"adam.exp_avg_sq.{i}"].clone()}
        self.draws, self.updates = int(shared["draws"]), int(shared["updates"])


# ---------------------------------------------------------------------------- LOOP
def run(request: ChunkRequest) -> ArmResult:
    """Run a chunk of R = len(run_ids) independent PPO agents for ``request.minutes``."""
    from torchrl.collectors import Collector

    from neorl_torch.baselines.dqn import make_env

    validate_ppo(request.params, request.arm, request.task)
    args = args_from_request(Args, request)
    torch.set_num_threads(request.threads)
    world, R = request.world, len(request.run_ids)
    T = steps_per_batch(BATCH_SECONDS, world.steps_per_second)
    steps_total = total_steps(request.minutes, world.steps_per_second, T)

    # SETUP: env, R policy and value networks, the action draws, the learner
    env = make_env(request)
    policy_net, value_net = make_networks(args, world, request.run_ids, request.seed)
    draw = CategoricalDraw(request.seed, request.run_ids)
    policy = ActionRepeat(TensorDictSequential(policy_net, draw), args.action_repeat)
    learner = PPOLearner(args, policy_net, value_net, request.seed, request.run_ids,
                         request.task == "watermaze", world.steps_per_second)
    collector = Collector(env, policy, frames_per_batch=R * T, total_frames=-1,
                          auto_register_policy_transforms=False, track_traj_ids=False)
    policy.restart()  # the collector's probe call was not a decision
    recorder = Recorder.for_chunk(request, {name: getattr(args, name) for name in PARAMS})

    step = 0
    recorder.start()
    try:
        batches = iter(collector)
        while step < steps_total:
            batch = next(batches)  # [R, T], acting with the current policy
            # ALGO LOGIC: one transition per decision; a PPO update when a rollout is complete
            learner_reward, figures = learner.observe(batch, step)
            step += T
            # TRY NOT TO MODIFY: bins of the true game reward, progress, TensorBoard
            recorder.record(batch.get(keys.NEXT), figures, learner_reward)
    finally:
        collector.shutdown()
    saved = None
    if request.save_agents:
        from neorl_torch.baselines.ppo_saved import ppo_payloads, saved_config

        saved = ppo_payloads(policy, draw, learner, saved_config(request), request.run_ids, step)
    return recorder.result(saved)


def main(argv: list[str] | None = None) -> ArmResult:
    """``python -m neorl_torch.baselines.ppo --runs 4 --minutes 2 --observation nres``."""
    args = parse_args(Args, argv, description=__doc__.splitlines()[0])
    return run_script("ppo", args, run, validate_ppo)


if __name__ == "__main__":
    main()
