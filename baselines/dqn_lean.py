"""DQN's compiled twin: the lean loop, on WaterWorld's engine with plain tensors (vector, nres).

The same algorithm, hyperparameters and random streams as the reference
(:mod:`~neorl_torch.baselines.dqn_reference`, torchrl's Collector, ``DQNLoss`` and
``ReplayBuffer``), without the torchrl plumbing: the engine's compiled step, the NRES inputs by a
compiled kernel, acting on batched matmuls (:class:`LeanQ`) and the gradient steps of a batch in
one compiled pass (:mod:`~neorl_torch.baselines.dqn_step`). Results agree with the reference in
distribution (float32 rounding makes runs drift apart), not bit for bit:
``tests/baselines/test_dqn_lean.py`` holds the two together. :func:`lean_supported` says which
chunks it runs; :func:`neorl_torch.baselines.dqn.run` picks the loop.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict.nn import TensorDictSequential
from torch import nn

from neorl_torch.agent.random import uniform
from neorl_torch.baselines import _lean_arm_kernels as kernels
from neorl_torch.baselines.common import torch_seed
from neorl_torch.baselines.dqn_config import PARAMS, Args
from neorl_torch.baselines.dqn_networks import QNetwork, dueling_q
from neorl_torch.baselines.dqn_policy import ActionRepeat, EpsilonGreedy, linear_schedule
from neorl_torch.baselines.dqn_reference import make_env, make_q_network
from neorl_torch.baselines.dqn_step import FusedLearner
from neorl_torch.baselines.dqn_transitions import n_step_returns
from neorl_torch.compiled import note_fallback
from neorl_torch.envs.engine import KIND_GREEN, KIND_RED
from neorl_torch.train.chunks import ArmResult, ChunkRequest
from neorl_torch.train.clock import steps_per_batch, total_steps
from neorl_torch.train.recorder import BATCH_SECONDS, Recorder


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


#: The component :func:`note_fallback` names where a DQN chunk runs the reference loop.
FALLBACK = "dqn (the torchrl loop, not the compiled loop)"


class LeanFallbackWarning(UserWarning):
    """A DQN chunk on WaterWorld's CPU runs the torchrl loop: the lean loop lacks an option."""


def lean_supported(request: ChunkRequest, args: Args) -> bool:
    """Whether the lean loop runs the chunk; where it cannot, say why (:func:`note_fallback`).

    It runs WaterWorld's vector and nres inputs without the options of :data:`LEAN_MISSING`;
    a chunk with one of them also warns (:class:`LeanFallbackWarning`).
    """
    if request.task != "waterworld" or args.observation not in ("nres", "vector"):
        note_fallback(FALLBACK, f"observation {args.observation!r} on task {request.task!r}: the "
                      "compiled loop runs WaterWorld's vector and nres inputs only")
        return False
    missing = [name for name in LEAN_MISSING if getattr(args, name)]
    if missing:
        import warnings

        warnings.warn(
            f"{request.arm}: the lean DQN loop has no {' or '.join(missing)}; this chunk runs "
            "the torchrl loop (the reference; several times slower)",
            LeanFallbackWarning, stacklevel=3)
        note_fallback(FALLBACK, f"the compiled loop has no {' or '.join(missing)}")
        return False
    return True


def run_lean(request: ChunkRequest, args: Args) -> ArmResult:
    """The reference loop on the WaterWorld engine directly, with plain tensors (vector, nres).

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
    world, R = request.world, len(request.run_ids)
    T = steps_per_batch(BATCH_SECONDS, world.steps_per_second)
    repeat = args.action_repeat
    steps_total = total_steps(request.minutes, world.steps_per_second, T)
    steps_per_minute = 60 * world.steps_per_second
    env = make_env(request)
    engine = env.engine
    actor = make_q_network(args, world, request.run_ids, request.seed)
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
    tables = qin.nres.kernel_tables()  # the maps, and each stream's block (share_ovc: one)
    C = world.num_creeps
    n_active = qin.nres.num_active

    def inputs(obs: torch.Tensor) -> Any:
        """Network input of observations [R, N, D_obs]."""
        if args.observation == "vector":
            return obs * qin.scale
        flat = obs.reshape(-1, D_obs).numpy()
        index = np.empty((flat.shape[0], n_active), dtype=np.int64)
        value = np.empty((flat.shape[0], n_active), dtype=np.float32)
        kernels.nres_sparse(flat, *tables, index, value)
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
    if request.save_agents:
        from neorl_torch.baselines.dqn_saved import dqn_payloads, learner_state, saved_config
  # the policy the Collector loop would have: at a decision step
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
