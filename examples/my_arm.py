"""An arm kind written outside neorl-torch: a small tabular Q-learner that owns its loop.

It is the complete example of docs/arms.md. A study names it by its import path, with this
folder on ``PYTHONPATH``::

    arms:
      - name: sector Q
        kind: "my_arm:SectorQ"
        params: {alpha: 0.1, epsilon: 0.1}

``train`` is the learner, as one would write it for any Gymnasium env; :class:`SectorQ` makes it
an arm kind (protocol version 1, :mod:`neorl_torch.studies.arm_api`): ``validate`` checks the
params before any run starts, ``cost`` tells the runner how dear a chunk is, and ``run`` trains
each run of the chunk on the env :class:`~neorl_torch.train.scored_env.ScoredRuns` hands it (run
r's world, every game step scored in 0.2 s bins) and returns the chunk's result.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from neorl_torch.config import ConfigError
from neorl_torch.studies.arm_api import ARM_API_VERSION, ArmResult, ChunkCost, ChunkRequest
from neorl_torch.train.scored_env import ScoredRuns

SECTORS = 8  # directions to the nearest green creep (and of the agent's velocity), 45 deg each
#: Runs 0-3 x 3 game minutes, seed 7 (``run_chunk`` of this kind), mean R/s over minute 2-3: 0.49
#: with these and the optimistic start; 0.06 with a zero start (gamma 0.99, epsilon 0.05)
DEFAULTS = {"alpha": 0.1, "gamma": 0.99, "epsilon": 0.1}


def sector(dx: float, dy: float) -> int:
    """Which of 8 directions (dx, dy) points to; 8 for a vector of length ~0."""
    if abs(dx) + abs(dy) < 1e-6:
        return SECTORS
    return int((math.atan2(dy, dx) + math.pi) / (2 * math.pi) * SECTORS) % SECTORS


def state_of(obs: np.ndarray) -> int:
    """The learner's state: direction to the nearest green creep x direction of its velocity."""
    x, y, vx, vy = obs[:4]
    creeps = obs[4:].reshape(-1, 5)  # x, y, vx, vy, kind (+1 green)
    green = creeps[creeps[:, 4] > 0]
    target = SECTORS
    if len(green):
        nearest = green[np.argmin(np.hypot(green[:, 0] - x, green[:, 1] - y))]
        target = sector(nearest[0] - x, nearest[1] - y)
    return target * (SECTORS + 1) + sector(vx, vy)


def train(env: Any, steps: int, rng: np.random.Generator, alpha: float, gamma: float,
          epsilon: float) -> np.ndarray:
    """Q-learning on ``env`` for ``steps`` steps; returns the table [states, actions]."""
    q = np.full(((SECTORS + 1) ** 2, env.action_space.n), 1.0)  # optimistic: try every action
    obs, _ = env.reset()
    s = state_of(obs)
    for _ in range(steps):
        a = int(rng.integers(q.shape[1])) if rng.random() < epsilon else int(q[s].argmax())
        obs, reward, _, _, _ = env.step(a)
        s_next = state_of(obs)
        q[s, a] += alpha * (reward + gamma * q[s_next].max() - q[s, a])
        s = s_next
    return q


class SectorQ:
    """The arm kind: ``kind: "my_arm:SectorQ"``, params ``alpha``, ``gamma``, ``epsilon``."""

    api_version = ARM_API_VERSION

    def validate(self, params: dict[str, Any], where: str, task: str) -> None:
        """Refuse unknown keys, values outside (0, 1], and any task but WaterWorld."""
        if task != "waterworld":
            raise ConfigError(f"{where}: my_arm:SectorQ runs on task 'waterworld' only, got "
                              f"task={task!r}")
        for key, value in params.items():
            if key not in DEFAULTS:
                raise ConfigError(f"unknown key {where}.{key}; allowed: {sorted(DEFAULTS)}")
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not 0 < value <= 1:
                raise ConfigError(f"{where}.{key} must be a number in (0, 1], got {value!r}")

    def cost(self, params: dict[str, Any]) -> ChunkCost:
        """Runs train one after another in Python: about 2 CPU s per run and game minute."""
        return ChunkCost(fixed=0.0, per_run=2.0, max_runs=10)

    def run(self, request: ChunkRequest) -> ArmResult:
        """Train every run of the chunk in its own world, seeded from (seed, run)."""
        params = {**DEFAULTS, **request.params}
        scores = ScoredRuns(request, hyperparameters=params)
        for index, run in enumerate(request.run_ids):
            rng = np.random.default_rng([request.seed, run])  # run r draws from (seed, r) only
            train(scores.env(index), scores.steps_per_run, rng, **params)
        return scores.result()
