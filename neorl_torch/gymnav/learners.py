"""Learners for the Gymnasium state-space studies: R independent runs each, as tensors.

Every learner reads the same tiles, those of a :class:`~neorl_torch.nres.box.BoxModality`: the
active features of the chosen dimensions at every resolution (and their crossing with the
velocity dims, if any). They share one interface, which :mod:`neorl_torch.gymnav.loop` drives:

- ``act(obs [R, d]) -> actions LongTensor [R]``;
- ``learn(obs, actions, rewards, next_obs, terminated, active)``: one transition per run;
  ``active`` [R] marks the runs that took it (a run that has finished its episodes waits, and
  learns nothing, while the others finish theirs);
- ``restart_draws(purpose)``: a fresh counter-based random stream per run for a new phase, so a
  phase's draws depend on (seed, run, phase, step) only, not on how long other runs took.

- :class:`NeoRLLearner`: the neoRL agent. Its OVFs learn from every transition; it never reads
  the reward. Behaviour comes from desire on a region of the tiled space.
- :class:`LinearQLearner`: Q-learning of one linear action-value function on the same tiles
  (tile coding: every resolution's active feature adds), from the env's reward. With weights
  starting at 0 and a reward of -1 per step it explores optimistically, as the tile-coded Sarsa
  of Sutton and Barto (2nd ed., section 10.1) does.
- :class:`DQNLearner`: DQN (Mnih et al., 2015) on the same tiles as a multi-hot input, one MLP
  per run as batched weights, with replay, a target network and Adam kept per run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict

from neorl_torch.agent import random as counter_random
from neorl_torch.agent.policy import FEATURES, NeoRLAgent
from neorl_torch.nres.box import LEARN_MASK, OBSERVATION_KEY, BoxModality


def _observation_state(obs: torch.Tensor) -> TensorDict:
    return TensorDict({OBSERVATION_KEY: obs}, batch_size=obs.shape[:-1])


def tile_features(modality: BoxModality, obs: torch.Tensor) -> torch.Tensor:
    """Active features of observations [R, d]: LongTensor [R, n] over the modality's F features."""
    return modality.features(_observation_state(obs))[:, 0, :]


class _FeatureCache:
    """The tile features of the last observation tensor seen.

    The loop hands the same tensor as ``next_obs`` of one step and ``obs`` of the next, unless
    an episode restarted (then it hands a new one).
    """

    def __init__(self, modality: BoxModality) -> None:
        self.modality = modality
        self._last: tuple[torch.Tensor, int, torch.Tensor] | None = None

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        if self._last is not None and self._last[0] is obs and self._last[1] == obs._version:
            return self._last[2]
        phi = tile_features(self.modality, obs)
        self._last = (obs, obs._version, phi)
        return phi


def num_features(modality: BoxModality) -> int:
    """F, the features of the navigation map and every extra map together."""
    return modality.navigation_map.num_features + sum(m.num_features for m in modality.extra_maps)


def _epsilon_greedy(q: torch.Tensor, u: torch.Tensor, epsilon: float) -> torch.Tensor:
    """Greedy on q [R, A] with ties broken by u[:, :A]; random with probability epsilon."""
    A = q.shape[1]
    best = q == q.amax(dim=-1, keepdim=True)
    greedy = torch.argmax(best * (1.0 + u[:, :A]), dim=-1)
    random_action = (u[:, A + 1] * A).long().clamp_max(A - 1)
    return torch.where(u[:, A] < epsilon, random_action, greedy)


class NeoRLLearner:
    """The neoRL agent on a Box modality: desire on a region, OVFs learned without reward.

    Args:
        modality (BoxModality): the tiles and the desired region.
        num_runs, num_actions (int): R and A.
        seed (int): run r draws from (seed, r).
        initial_value (float): every OVF's value before learning, in [0, 1]. 0 is the paper's
            agent; 1 ("every tile is reachable at once") is optimism in the face of
            uncertainty: an action's value falls only as it fails to reach a tile, so untried
            actions are tried first, and the agent explores without a reward, the way
            Sutton and Barto's tile-coded Sarsa explores Mountain Car with weights at 0 and a
            reward of -1 (2nd ed., section 10.1).
        learn_every (int): transitions per TD batch (the agent acts on OVFs at most that many
            steps old; the WaterWorld trainer learns every 10 steps).
        **agent_options: :class:`~neorl_torch.agent.policy.NeoRLAgent` options (``alpha``,
            ``gamma``, ``epsilon``, ``coupling``, ``step_size``, ``exploration_bonus``, ...).
    """

    name = "neoRL"

    def __init__(self, modality: BoxModality, num_runs: int, num_actions: int, seed: int,
                 initial_value: float = 0.0, learn_every: int = 1,
                 **agent_options: object) -> None:
        if isinstance(initial_value, bool) or not isinstance(initial_value, (int, float)) \
                or not 0 <= initial_value <= 1:
            raise ValueError(f"neoRL: initial_value must be a number in [0, 1], got "
                             f"{initial_value!r}")
        if isinstance(learn_every, bool) or not isinstance(learn_every, int) or learn_every < 1:
            raise ValueError(f"neoRL: learn_every must be an integer >= 1, got {learn_every!r}")
        self.modality = modality
        self.seed = seed
        self.learn_every = learn_every
        self.agent = NeoRLAgent([modality], num_runs, num_actions=num_actions,
                                desire=(1.0, 0.0), seed=seed, **agent_options)
        if initial_value:
            layer = self.agent.layers[modality.name]
            for j, b in enumerate(layer.blocks):
                # Q_k sums one weight per block OVF k reads: each holds value / (blocks read).
                share = initial_value / layer.reads_per_ovf[b.k0 : b.k0 + b.width]
                layer.block_weights(j).copy_(share.expand_as(layer.block_weights(j)))
        self._phi: torch.Tensor | None = None
        self._pending: list[tuple[torch.Tensor, ...]] = []

    def restart_draws(self, purpose: str) -> None:
        """A fresh random stream per run for a new phase (see the module docstring)."""
        self.flush()
        self.agent._keys.copy_(counter_random.run_keys(
            self.seed, range(self.agent.num_runs), f"agent{purpose}"))
        self.agent._steps_taken.zero_()

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Greedy on the region's desire-weighted OVFs (ties at random, epsilon exploration)."""
        state = self.agent(_observation_state(obs))
        self._phi = state.get((FEATURES, self.modality.name))
        return state.get("action")

    def learn(self, obs, actions, rewards, next_obs, terminated, active) -> None:
        """Queue the transition; TD-learn every OVF from ``learn_every`` of them, in order.

        The reward is not read.
        """
        phi = self._phi if self._phi is not None else self.modality.features(
            _observation_state(obs))
        self._pending.append((obs, actions, phi, next_obs, active))
        self._phi = None
        if len(self._pending) >= self.learn_every:
            self.flush()

    def flush(self) -> None:
        """Learn the queued transitions now."""
        if not self._pending:
            return
        columns = zip(*self._pending, strict=True)
        obs, actions, phi, next_obs, active = (torch.stack(x, dim=1) for x in columns)
        self._pending = []
        R, T = actions.shape
        batch = TensorDict({
            OBSERVATION_KEY: obs, "action": actions, (FEATURES, self.modality.name): phi,
            "next": {OBSERVATION_KEY: next_obs, LEARN_MASK: active},
        }, batch_size=[R, T])
        self.agent.learn(batch)

    def set_region(self, region: dict | None) -> None:
        """Desire another region, at once."""
        self.flush()
        self.modality.set_region(region)


class LinearQLearner:
    """Linear Q-learning on the tiles, from the env's reward, R runs as one weight tensor.

    ``Q(s, a) = sum_j W[f_j, a]`` over the n active features; per step
    ``delta = r + gamma (1 - terminated) max_b Q(s', b) - Q(s, a)`` and
    ``W[f_j, a] += alpha / n * delta``. Weights start at 0.

    Args:
        modality (BoxModality): the tiles (its region is not read).
        num_runs, num_actions (int): R and A.
        seed (int): run r draws from (seed, r).
        alpha (float): step size of Q(s, a) per update, in (0, 1].
        gamma (float): discount, in [0, 1].
        epsilon (float): exploration rate, in [0, 1].
    """

    name = "linear Q"

    def __init__(self, modality: BoxModality, num_runs: int, num_actions: int, seed: int,
                 alpha: float = 0.5, gamma: float = 1.0, epsilon: float = 0.0) -> None:
        for label, value, low_open in (("alpha", alpha, True), ("gamma", gamma, False),
                                       ("epsilon", epsilon, False)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                (0 < value <= 1) if low_open else (0 <= value <= 1)
            ):
                raise ValueError(f"linear Q: {label} must be a number in "
                                 f"{'(0, 1]' if low_open else '[0, 1]'}, got {value!r}")
        self.modality, self.seed = modality, seed
        self.alpha, self.gamma, self.epsilon = float(alpha), float(gamma), float(epsilon)
        self.num_runs, self.num_actions = num_runs, num_actions
        self.weights = torch.zeros(num_runs, num_features(modality), num_actions)
        self._runs = torch.arange(num_runs).unsqueeze(-1)  # [R, 1]
        self._features = _FeatureCache(modality)
        self.restart_draws("")

    def restart_draws(self, purpose: str) -> None:
        """A fresh random stream per run for a new phase."""
        self._keys = counter_random.run_keys(self.seed, range(self.num_runs), f"linq{purpose}")
        self._step = 0

    def values(self, phi: torch.Tensor) -> torch.Tensor:
        """Q [R, A] at active features phi [R, n]."""
        return self.weights[self._runs, phi].sum(dim=1)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Epsilon-greedy on Q, ties at random."""
        u = counter_random.uniform(self._keys, self._step, self.num_actions + 2)
        self._step += 1
        return _epsilon_greedy(self.values(self._features(obs)), u, self.epsilon)

    def learn(self, obs, actions, rewards, next_obs, terminated, active) -> None:
        """One Q-learning step per active run."""
        phi, next_phi = self._features(obs), self._features(next_obs)
        q = self.values(phi).gather(1, actions.unsqueeze(1)).squeeze(1)
        bootstrap = self.values(next_phi).amax(dim=1) * (~terminated).float()
        delta = (rewards.float() + self.gamma * bootstrap - q) * active.float()
        n = phi.shape[1]
        act = actions.unsqueeze(1).expand_as(phi)
        self.weights.index_put_((self._runs.expand_as(phi), phi, act),
                                (self.alpha / n * delta).unsqueeze(1).expand_as(phi).contiguous(),
                                accumulate=True)


@dataclass
class DQNOptions:
    """DQN's settings (the defaults are common ones for classic-control tasks)."""

    hidden: int = 64
    lr: float = 1e-3
    gamma: float = 0.99
    batch_size: int = 32
    buffer_size: int = 20000
    learning_starts: int = 500
    train_every: int = 1
    target_every: int = 500
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    epsilon_steps: int = 5000

    def validate(self) -> None:
        """Raise ValueError naming the first setting out of range."""
        for label in ("hidden", "batch_size", "buffer_size", "train_every", "target_every",
                      "epsilon_steps"):
            value = getattr(self, label)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"dqn: {label} must be an integer >= 1, got {value!r}")
        if isinstance(self.learning_starts, bool) or not isinstance(self.learning_starts, int) \
                or self.learning_starts < 0:
            raise ValueError(f"dqn: learning_starts must be an integer >= 0, got "
                             f"{self.learning_starts!r}")
        for label in ("lr", "gamma", "epsilon_start", "epsilon_end"):
            value = getattr(self, label)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                0 <= value <= 1
            ) or (label == "lr" and value == 0):
                raise ValueError(f"dqn: {label} must be a number in [0, 1] (lr > 0), got "
                                 f"{value!r}")


class DQNLearner:
    """DQN on the tiles' multi-hot code, one MLP (F -> H -> H -> A) per run as batched weights.

    The first layer is a sum of the active features' rows (a multi-hot input times a matrix,
    without the dense input). Each run has its own replay memory, target network, exploration
    schedule and Adam moments and step count, so runs never mix. Loss: Huber on
    ``r + gamma (1 - terminated) max_b Q_target(s', b) - Q(s, a)``.
    """

    name = "DQN"

    def __init__(self, modality: BoxModality, num_runs: int, num_actions: int, seed: int,
                 options: DQNOptions | None = None) -> None:
        self.options = options or DQNOptions()
        self.options.validate()
        self.modality, self.seed = modality, seed
        self.num_runs, self.num_actions = num_runs, num_actions
        R, F, H, A = num_runs, num_features(modality), self.options.hidden, num_actions
        shapes = {"w1": (F, H), "b1": (H,), "w2": (H, H), "b2": (H,), "w3": (H, A), "b3": (A,)}
        fan_in = {"w1": modality.navigation_map.num_resolutions + len(modality.extra_maps)
                  * modality.navigation_map.num_resolutions, "b1": 1, "w2": H, "b2": 1,
                  "w3": H, "b3": 1}
        self.params = {k: torch.zeros(R, *s) for k, s in shapes.items()}
        for r in range(R):  # initial weights from (seed, r) alone
            g = torch.Generator().manual_seed(int(counter_random.run_keys(seed, [r], "dqninit")[0]))
            for k, s in shapes.items():
                bound = 1.0 / math.sqrt(fan_in[k])
                self.params[k][r] = (torch.rand(s, generator=g) * 2 - 1) * bound
        for p in self.params.values():
            p.requires_grad_(True)
        self.target = {k: p.detach().clone() for k, p in self.params.items()}
        self._m = {k: torch.zeros_like(p) for k, p in self.params.items()}
        self._v = {k: torch.zeros_like(p) for k, p in self.params.items()}
        self._updates = torch.zeros(R)  # Adam's step count, per run
        n = modality.navigation_map.num_resolutions * (1 + len(modality.extra_maps))
        C = self.options.buffer_size
        self._memory = {"phi": torch.zeros(R, C, n, dtype=torch.long),
                        "next_phi": torch.zeros(R, C, n, dtype=torch.long),
                        "action": torch.zeros(R, C, dtype=torch.long),
                        "reward": torch.zeros(R, C), "terminated": torch.zeros(R, C)}
        self._stored = torch.zeros(R, dtype=torch.long)  # transitions stored so far, per run
        self._steps = torch.zeros(R, dtype=torch.long)  # env steps taken, per run
        self._runs = torch.arange(R)
        self._features = _FeatureCache(modality)
        self.restart_draws("")

    def restart_draws(self, purpose: str) -> None:
        """A fresh random stream per run for a new phase."""
        self._keys = counter_random.run_keys(self.seed, range(self.num_runs), f"dqn{purpose}")
        self._step = 0

    def _q(self, params: dict, phi: torch.Tensor) -> torch.Tensor:
        """Q [R, B, A] at active features phi [R, B, n]."""
        R = phi.shape[0]
        h = params["w1"][torch.arange(R).view(R, 1, 1), phi].sum(dim=2) + params["b1"][:, None]
        h = torch.relu(h)
        h = torch.relu(torch.bmm(h, params["w2"]) + params["b2"][:, None])
        return torch.bmm(h, params["w3"]) + params["b3"][:, None]

    def epsilon(self) -> torch.Tensor:
        """Each run's exploration rate [R]: linear from start to end over ``epsilon_steps``."""
        o = self.options
        frac = (self._steps.float() / o.epsilon_steps).clamp(max=1.0)
        return o.epsilon_start + frac * (o.epsilon_end - o.epsilon_start)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Epsilon-greedy on the online network."""
        u = counter_random.uniform(self._keys, self._step, self.num_actions + 2)
        self._step += 1
        with torch.no_grad():
            q = self._q(self.params, self._features(obs).unsqueeze(1))[:, 0]
        A = self.num_actions
        best = q == q.amax(dim=-1, keepdim=True)
        greedy = torch.argmax(best * (1.0 + u[:, :A]), dim=-1)
        random_action = (u[:, A + 1] * A).long().clamp_max(A - 1)
        return torch.where(u[:, A] < self.epsilon().double(), random_action, greedy)

    def learn(self, obs, actions, rewards, next_obs, terminated, active) -> None:
        """Store the transition of every active run; train and sync targets on schedule."""
        o = self.options
        slot = self._stored % o.buffer_size
        for key, value in (("phi", self._features(obs)), ("next_phi", self._features(next_obs)),
                           ("action", actions), ("reward", rewards.float()),
                           ("terminated", terminated.float())):
            old = self._memory[key][self._runs, slot]
            mask = active.view(-1, *([1] * (value.dim() - 1)))
            self._memory[key][self._runs, slot] = torch.where(mask, value, old)
        self._stored += active.long()
        self._steps += active.long()
        train = active & (self._steps > o.learning_starts) & (self._steps % o.train_every == 0)
        if bool(train.any()):
            self._train(train)
        sync = active & (self._steps % o.target_every == 0)
        if bool(sync.any()):
            for k, p in self.params.items():
                self.target[k][sync] = p.detach()[sync]

    def _train(self, train: torch.Tensor) -> None:
        """One Adam step on a replay batch, for the runs in ``train`` [R] only."""
        o = self.options
        u = counter_random.uniform(self._keys, self._step, o.batch_size)  # [R, B]
        self._step += 1
        filled = self._stored.clamp(max=o.buffer_size).unsqueeze(1)  # [R, 1]
        idx = (u * filled).long().clamp_max(filled - 1)
        runs = self._runs.unsqueeze(1)
        mem = {k: v[runs, idx] for k, v in self._memory.items()}
        with torch.no_grad():
            best_next = self._q(self.target, mem["next_phi"]).amax(dim=2)
            target = mem["reward"] + o.gamma * (1 - mem["terminated"]) * best_next
        q = self._q(self.params, mem["phi"]).gather(2, mem["action"].unsqueeze(2)).squeeze(2)
        loss = torch.nn.functional.smooth_l1_loss(q, target, reduction="none").mean(dim=1)
        grads = torch.autograd.grad((loss * train.float()).sum(), list(self.params.values()))
        self._updates += train.float()
        beta1, beta2, eps = 0.9, 0.999, 1e-8
        with torch.no_grad():
            for (k, p), g in zip(self.params.items(), grads, strict=True):
                mask = train.view(-1, *([1] * (p.dim() - 1))).float()
                t = self._updates.clamp(min=1).view(-1, *([1] * (p.dim() - 1)))
                self._m[k] += mask * (1 - beta1) * (g - self._m[k])
                self._v[k] += mask * (1 - beta2) * (g * g - self._v[k])
                m_hat = self._m[k] / (1 - beta1 ** t)
                v_hat = self._v[k] / (1 - beta2 ** t)
                p -= mask * o.lr * m_hat / (v_hat.sqrt() + eps)


def check_seed(seed: int) -> int:
    """A seed: a non-negative integer."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {seed!r}")
    return int(seed)
