# Linear Q-learning baseline on the NRES one-hot features, R runs batched as tensors.
"""Linear Q-learning on the NRES features: ordinary monolithic RL on what neoRL reads.

Arm kind ``linear-q``. The features are those of the neoRL PC+OVC agent (and of the ``nres``
DQN): the multi-resolution place-cell map of the agent's position (377 one-hot features, 6
active) and, for each creep, the multi-resolution object-vector map of agent - creep (377 per
block, 6 active), the OVC block signed by the creep's anticipated reward (+1 green, -1 red; the
neoRL agent weights each OVC stream by it, and without it green and red look the same). With
``share_ovc`` (default) all creeps share one OVC block, as all OVC streams share one set of OVFs
in neoRL (F = 2 x 377 = 754); without it each creep slot has its own (F = 4 x 377 = 1508).

One linear action-value function per run, learned from the game's reward: weights
``W: [R, A, F]`` (runs x actions x features), ``Q(s, a) = sum_j v_j W[a, f_j]`` over the n = 24
active features ``f_j`` with values ``v_j`` (+1 or -1). Q-learning, semi-gradient, one update
per step in time order: ``delta = r + gamma * max_b Q(s', b) - Q(s, a)`` and
``W[a, f_j] += alpha / n * delta * v_j`` (so Q(s, a) moves by alpha * delta). The task is
continuing: every step bootstraps. Behaviour: epsilon-greedy, ties broken at random, with draws
from a counter-based stream per run (run r behaves the same in any chunk). The runs are one
tensor; there is no Python loop over runs.

Unlike neoRL, this learner has one value function for the one task the reward defines: it must
learn from reward what neoRL's desire supplies, and it cannot be re-targeted without relearning.

Its tuning search, its figures with the defaults and its speed are in docs/baselines.md. On the
CPU a chunk runs in a lean loop on the engine (:func:`_run_lean`, the compiled twin of the
Collector loop below, the same bits).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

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
    runs_compiled_loop,
)
from neorl_torch.baselines.nres_features import NRESFeatures
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.train.chunks import ArmResult, ChunkRequest, check_task
from neorl_torch.train.clock import BATCH_SECONDS, steps_per_batch, total_steps
from neorl_torch.train.recorder import Recorder
from neorl_torch.train.saved_agent import SavedAgent


@dataclass
class Args(CommonArgs):
    """Linear Q-learning parameters; the algorithm fields are the ``linear-q`` arm's params.

    ``task`` (a common argument): waterworld only.
    """

    # Common arguments: CommonArgs' (runs, minutes, seed, threads, tb_dir, task)

    # Algorithm specific arguments
    alpha: float = param(0.4, low=0, high=1, low_open=True)
    """step size: Q(s, a) moves by alpha * delta per update"""
    gamma: float = param(0.98, low=0, high=1, high_open=True)
    """discount factor (per game step)"""
    epsilon: float = param(0.05, low=0, high=1)
    """exploration rate: probability of a uniformly random action"""
    share_ovc: bool = param(True)
    """all creep slots share one OVC weight block (as neoRL's OVC streams share OVFs)"""
    reward_after_minutes: float | None = param(None, low=0)
    """the learner sees reward 0 before this game minute (latent learning); none: always"""


PARAMS = algorithm_fields(Args)


def validate_linear_q(params: dict[str, Any], where: str, task: str = "waterworld") -> Args:
    """Check a linear-Q arm's parameters (the algorithm fields of :class:`Args`) and its task.

    Returns:
        Args: the typed parameters (the common fields at their defaults).

    Raises:
        ConfigError: naming the bad key and value.
    """
    check_task(task, ("waterworld",), "kind 'linear-q' (its NRES features read the creeps)", where)
    return params_from_dict(Args, params, where)


def make_env(request: ChunkRequest) -> WaterWorldTorchEnv:
    """R = len(run_ids) fresh worlds; world r draws from (seed, run_ids[r])."""
    return WaterWorldTorchEnv(
        len(request.run_ids), request.world, seed=request.seed, world_ids=request.run_ids
    )


# ---------------------------------------------------------------------------- AGENT
class LinearQ(TensorDictModuleBase):
    """R linear Q-learners over NRES features; as a policy: epsilon-greedy, ties at random.

    Args:
        features (NRESFeatures): the feature map.
        num_runs (int): R.
        alpha, gamma, epsilon (float): see :class:`Args`.
        seed (int): the arm's seed; run r draws from (seed, run_ids[r]).
        run_ids (list of int): run indices.
        num_actions (int): A.

    Reads ``agent_position``, ``creep_position``, ``creep_kind``; writes ``action`` [R] and
    ``action_value`` [R, A].
    """

    in_keys = [keys.AGENT_POSITION, keys.CREEP_POSITION, keys.CREEP_KIND]  # noqa: RUF012
    out_keys = [keys.ACTION, "action_value"]  # noqa: RUF012

    def __init__(
        self,
        features: NRESFeatures,
        num_runs: int,
        alpha: float,
        gamma: float,
        epsilon: float,
        seed: int,
        run_ids: list[int],
        num_actions: int = 4,
    ) -> None:
        super().__init__()
        self.features = features
        self.alpha, self.gamma, self.epsilon = alpha, gamma, epsilon
        self.num_actions = num_actions
        self.W = torch.zeros(num_runs, num_actions, features.num_features)  # [R, A, F]
        self.keys = run_keys(seed, run_ids, "linear-q")
        self.calls = 0

    def q_values(self, index: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
        """Q [..., R, A] from active features and values [..., R, n]."""
        runs = torch.arange(self.W.shape[0]).unsqueeze(-1)  # [R, 1], broadcast with [..., R, n]
        rows = self.W.transpose(1, 2)[runs, index]  # [..., R, n, A]
        return (rows * value.unsqueeze(-1)).sum(-2)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        """Act on states [R]: greedy on Q with random ties, a uniform action with prob. eps."""
        q = self.q_values(*self.features(td))  # [R, A]
        u = uniform(self.keys, self.calls, self.num_actions + 2).to(q.dtype)  # [R, A + 2]
        self.calls += 1
        best = q >= q.max(dim=-1, keepdim=True).values
        greedy = torch.where(best, u[:, : self.num_actions], -1.0).argmax(dim=-1)  # random tie
        random_action = (u[:, -1] * self.num_actions).long().clamp_(max=self.num_actions - 1)
        action = torch.where(u[:, -2] < self.epsilon, random_action, greedy)
        td.set(keys.ACTION, action)
        td.set("action_value", q)
        return td

    def learn(self, batch: TensorDictBase, reward: torch.Tensor) -> torch.Tensor:
        """Q-learning on a collector batch [R, T], one step at a time in time order.

        Args:
            batch: the batch (states, actions, and ``("next", ...)`` states).
            reward (Tensor, [R, T]): the reward the learner sees.

        Returns:
            Tensor, [R, T]: the TD errors.
        """
        index, value = self.features(batch)  # [R, T, n]
        next_index, next_value = self.features(batch.get(keys.NEXT))
        action = batch.get(keys.ACTION)  # [R, T]
        R, A, F = self.W.shape
        n = index.shape[-1]
        runs = torch.arange(R).unsqueeze(-1)  # [R, 1]
        W = self.W.view(-1)  # [R * A * F]
        deltas = []
        for t in range(action.shape[1]):
            q = self.q_values(index[:, t], value[:, t])  # [R, A]
            q_next = self.q_values(next_index[:, t], next_value[:, t]).max(dim=-1).values  # [R]
            a = action[:, t]
            delta = reward[:, t] + self.gamma * q_next - q.gather(1, a.unsqueeze(1)).squeeze(1)
            flat = (runs * A + a.unsqueeze(1)) * F + index[:, t]  # [R, n] into W.view(-1)
            W.index_put_((flat.reshape(-1),),
                         (self.alpha / n * delta.unsqueeze(1) * value[:, t]).reshape(-1),
                         accumulate=True)  # repeats (two creeps in one tile) add up
            deltas.append(delta)
        return torch.stack(deltas, dim=1)


# ---------------------------------------------------------------------------- LOOP
def run(
    request: ChunkRequest, implementation: str | None = None, lean: bool | None = None
) -> ArmResult:
    """Run a chunk of R = len(run_ids) independent linear Q-learners for ``request.minutes``.

    On the CPU the chunk runs in :func:`_run_lean`, its compiled twin, the same numbers without
    the torchrl plumbing; ``implementation="reference"`` (and any other device) runs the
    Collector loop below (:func:`~neorl_torch.baselines.common.runs_compiled_loop`; ``lean`` is
    its deprecated alias).
    """
    from torchrl.collectors import Collector

    validate_linear_q(request.params, request.arm, request.task)
    args = args_from_request(Args, request)
    if runs_compiled_loop(request, implementation, lean, "linear-q"):
        return _run_lean(request, args)
    world, R = request.world, len(request.run_ids)
    T = steps_per_batch(BATCH_SECONDS, world.steps_per_second)  # game steps per batch
    steps_total = total_steps(request.minutes, world.steps_per_second, T)
    steps_per_minute = 60 * world.steps_per_second

    # SETUP: env, agents, collector
    env = make_env(request)
    agent = LinearQ(
        NRESFeatures(world, args.share_ovc), R, args.alpha, args.gamma, args.epsilon,
        request.seed, request.run_ids,
    )
    collector = Collector(
        env,
        agent,
        frames_per_batch=R * T,
        total_frames=-1,
        auto_register_policy_transforms=False,
        track_traj_ids=False,
    )
    recorder = Recorder.for_chunk(request, {name: getattr(args, name) for name in PARAMS})

    step = 0
    recorder.start()
    try:
        batches = iter(collector)
        while step < steps_total:
            batch = next(batches)  # [R, T]

            # ALGO LOGIC: learn from the batch, with the reward the learner may see
            reward = batch.get((keys.NEXT, keys.REWARD)).squeeze(-1)  # [R, T]
            if args.reward_after_minutes is not None:
                hidden_steps = args.reward_after_minutes * steps_per_minute - step
                reward = reward * (torch.arange(T) >= hidden_steps).to(reward.dtype)
            delta = agent.learn(batch, reward)
            step += T

            # TRY NOT TO MODIFY: bins of the true game reward, progress, TensorBoard
            recorder.record(
                batch.get(keys.NEXT),
                {"abs_td_error": delta.abs().mean().item(),
                 "q_values": batch.get("action_value").max(-1).values.mean().item()},
                reward,
            )
    finally:
        collector.shutdown()
    saved = None
    if request.save_agents:
        saved = linear_q_payloads(agent, saved_config(request), request.run_ids, step)
    return recorder.result(saved)


def _run_lean(request: ChunkRequest, args: Args) -> ArmResult:
    """:func:`run` straight on the WaterWorld engine: the same numbers, to the bit.

    The Collector loop's steps without TensorDicts: per step one compiled call chooses every
    run's action from the features of its state (:func:`~._lean_arm_kernels.linear_q_act`), the
    engine steps, and one call computes the features of the states arrived in; per batch one
    call makes the T updates of every run in time order (:func:`~._lean_arm_kernels.
    linear_q_learn`). The same env, world resets, random counter and float32 arithmetic as the
    Collector loop (``tests/baselines/test_lean_arms.py`` runs both).
    """
    import numpy as np

    from neorl_torch.baselines import _lean_arm_kernels as kernels
    from neorl_torch.envs.engine import KIND_GREEN

    world, R = request.world, len(request.run_ids)
    T = steps_per_batch(BATCH_SECONDS, world.steps_per_second)
    steps_total = total_steps(request.minutes, world.steps_per_second, T)
    steps_per_minute = 60 * world.steps_per_second
    env = make_env(request)
    engine = env.engine
    features = NRESFeatures(world, args.share_ovc)
    agent = LinearQ(features, R, args.alpha, args.gamma, args.epsilon, request.seed,
                    request.run_ids)
    recorder = Recorder.for_chunk(request, {name: getattr(args, name) for name in PARAMS})
    tables = features.kernel_tables()
    n = (1 + world.num_creeps) * len(features.pc.navigation_map.resolutions)
    A = agent.num_actions
    W = agent.W.numpy()
    keys_np = agent.keys.numpy()
    epsilon, gamma = np.float32(args.epsilon), np.float32(args.gamma)
    step_size = np.float32(args.alpha / n)
    index = np.zeros((R, T + 1, n), dtype=np.int64)  # column t: step t's state; T: the next
    value = np.zeros((R, T + 1, n), dtype=np.float32)
    actions = np.zeros((R, T), dtype=np.int64)
    q_values = np.zeros((R, T, A), dtype=np.float32)
    deltas = np.zeros((R, T), dtype=np.float32)
    rewards = np.zeros((R, T))
    rewards32 = np.zeros((R, T), dtype=np.float32)
    green = np.zeros((R, T), dtype=np.int64)
    red = np.zeros((R, T), dtype=np.int64)

    def state_features(t: int) -> None:
        kernels.nres_features(engine._bodies, engine._origin, engine._creep_kind, KIND_GREEN,
                              *tables, t, index, value)

    engine.reset()  # the Collector's reset
    calls = 1  # the Collector's probe call of the policy drew once
    state_features(0)
    step = 0
    recorder.start()
    while step < steps_total:
        for t in range(T):
            kernels.linear_q_act(W, index, value, keys_np, calls, epsilon, t, actions, q_values)
            calls += 1
            events = engine._step_compiled(actions[:, t])
            kernels.outcome(events.reward, events.caught, events.contact_kind, KIND_GREEN, t,
                            rewards, rewards32, green, red)
            state_features(t + 1)

        # ALGO LOGIC: learn from the batch, with the reward the learner may see
        reward = torch.from_numpy(rewards32)
        if args.reward_after_minutes is not None:
            hidden_steps = args.reward_after_minutes * steps_per_minute - step
            reward = reward * (torch.arange(T) >= hidden_steps).to(reward.dtype)
        kernels.linear_q_learn(W, index, value, actions, reward.numpy(), gamma, step_size, deltas)
        index[:, 0], value[:, 0] = index[:, T], value[:, T]
        step += T
        agent.calls = calls

        # TRY NOT TO MODIFY: bins of the true game reward, progress, TensorBoard
        recorder.record_outcome(
            rewards, green, red,
            losses={"abs_td_error": torch.from_numpy(deltas).abs().mean().item(),
                    "q_values": torch.from_numpy(q_values).max(-1).values.mean().item()},
            learner_reward=reward,
        )
    saved = None
    if request.save_agents:
        saved = linear_q_payloads(agent, saved_config(request), request.run_ids, step)
    return recorder.result(saved)


# ---------------------------------------------------------------------------- SAVED AGENTS
def saved_config(request: ChunkRequest) -> dict[str, Any]:
    """The JSON-able config of a linear-Q arm's saved agents (in the saved-agent files)."""
    import dataclasses

    return {"kind": "linear-q", "arm": request.arm, "task": request.task,
            "params": request.params, "world": dataclasses.asdict(request.world),
            "seed": int(request.seed), "minutes": float(request.minutes)}


def linear_q_payloads(agent: LinearQ, config: dict[str, Any], run_ids: list[int], steps: int
                      ) -> list[dict[str, Any]]:
    """One saved-agent payload per run: its weights W [A, F] (and the shared step counter)."""
    from neorl_torch.train.agent_file import make_payload

    shared = {"calls": torch.tensor(agent.calls)}
    return [make_payload(config, run, steps, {"W": agent.W[r]}, shared)
            for r, run in enumerate(run_ids)]


class SavedLinearQ(SavedAgent):
    """Saved linear Q runs; they keep learning from the game's reward unless ``learning`` is off."""

    def build(self, state: dict[str, torch.Tensor], shared: dict[str, torch.Tensor]) -> Any:
        """The saved config's learners with the saved weights."""
        args = Args(**self.config["params"])
        agent = LinearQ(
            NRESFeatures(self.world(), args.share_ovc), self.num_runs, args.alpha, args.gamma,
            args.epsilon, self.config["seed"], self.run_ids,
        )
        self.fit({"W": agent.W}, state)
        agent.W.copy_(state["W"])
        agent.calls = int(shared["calls"])
        self.learning = True
        return agent

    def learn(self, batch: TensorDictBase) -> None:
        """Q-learning on a collector batch [R, T] with the game's reward (as in training)."""
        if self.learning:
            self.policy.learn(batch, batch.get((keys.NEXT, keys.REWARD)).squeeze(-1))

    @torch.no_grad()
    def values_at(self, run: int, states: TensorDictBase) -> torch.Tensor:
        """Run ``run``'s action values [N, A] at N states."""
        index, value = self.policy.features(states)  # [N, n]
        rows = self.policy.W[run].T[index]  # [N, n, A]
        return (rows * value.unsqueeze(-1)).sum(-2)


def main(argv: list[str] | None = None) -> ArmResult:
    """``python -m neorl_torch.baselines.linear_q --runs 4 --minutes 2``."""
    args = parse_args(Args, argv, description=__doc__.splitlines()[0])
    return run_script("linear-q", args, run, validate_linear_q)


if __name__ == "__main__":
    main()
