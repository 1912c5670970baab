"""``neorl-torch eval``: saved agents on fresh worlds, with or without learning, any desire.

Each group of saved runs of one arm is loaded as one batched policy (:func:`load_agent`) and run
for ``minutes`` of game time on fresh worlds: world r draws from (eval seed, run id), with an
eval seed of its own (by default derived from the arm's seed, so never the worlds it learned
in). Reported per arm: the reward rate (R/s) over runs with its 95 % Student-t interval, and the
green and red catches per second (on the water maze: platform reaches, and 0).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from neorl_torch.train.clock import BATCH_SECONDS, steps_per_batch, total_steps
from neorl_torch.train.saved_agent import SavedAgent


@dataclass
class EvalResult:
    """What an evaluation measured, per run.

    Attributes:
        arm (str), kind (str): the agents' arm and kind.
        run_ids (list[int]): the runs.
        seed (int): the eval worlds' seed.
        minutes (float): game minutes evaluated.
        learning (bool): whether the agents kept learning.
        desire (tuple of float, optional): the desire set for the evaluation (neoRL).
        reward_per_s, green_per_s, red_per_s (ndarray, [R]): rates over the whole evaluation.
    """

    arm: str
    kind: str
    run_ids: list[int]
    seed: int
    minutes: float
    learning: bool
    desire: tuple[float, float] | None
    reward_per_s: np.ndarray
    green_per_s: np.ndarray
    red_per_s: np.ndarray

    def summary(self) -> str:
        """One line: R/s with its interval, green and red per second."""
        from neorl_torch.train.metrics import mean_interval

        interval = mean_interval(self.reward_per_s)
        half = "n/a (1 run)" if math.isnan(interval.half_width) else f"{interval.half_width:.3f}"
        what = "learning" if self.learning else "not learning"
        desire = "" if self.desire is None else f", desire ({self.desire[0]:g}, {self.desire[1]:g})"
        return (
            f"{self.arm} ({self.kind}, {len(self.run_ids)} runs): {self.minutes:g} game-min on "
            f"fresh worlds (seed {self.seed}), {what}{desire}: {interval.mean:.3f} +- {half} R/s "
            f"(95 % interval), green {self.green_per_s.mean():.3f}/s, "
            f"red {self.red_per_s.mean():.3f}/s"
        )


def eval_seed(arm_seed: int) -> int:
    """The default seed of the eval worlds: derived from the arm's seed, not equal to it."""
    entropy = np.random.SeedSequence(int(arm_seed), spawn_key=(0x6576616C,))  # "eval"
    return int(entropy.generate_state(1, np.uint32)[0] >> 1)


def playback_env(
    agent: SavedAgent,
    seed: int | None,
    desire: Sequence[float] | None,
    learning: bool,
) -> tuple[Any, int, bool]:
    """Set saved agents up for playback and build their fresh worlds (for eval and watch).

    Returns:
        (env, seed, learning): the batched env on ``seed`` (default :func:`eval_seed` of the
        arm's), the seed used, and whether the agents keep learning (only kinds that can).
    """
    seed = eval_seed(agent.config["seed"]) if seed is None else int(seed)
    if desire is not None:
        agent.set_desire(list(desire))
    learning = bool(learning and agent.can_learn)
    if hasattr(agent, "learning"):
        agent.learning = learning
    return agent.make_env(seed), seed, learning


def evaluate(
    agent: SavedAgent,
    minutes: float = 2.0,
    seed: int | None = None,
    learning: bool = True,
    desire: Sequence[float] | None = None,
) -> EvalResult:
    """Run saved agents on fresh worlds and measure their reward and catch rates.

    Args:
        agent: from :func:`~neorl_torch.playback.load_agent`.
        minutes (float): game minutes per run (> 0).
        seed (int, optional): the eval worlds' seed (default :func:`eval_seed` of the arm's).
        learning (bool): keep learning while evaluated (kinds that can learn: neoRL, linear Q,
            and DQN agents saved with their learner state).
        desire (pair of float, optional): neoRL only: desire (green, red) for the whole
            evaluation, set before the first step (re-valuation without relearning).
    """
    from torchrl.collectors import Collector

    from neorl_torch.train.recorder import batch_outcome

    if not (isinstance(minutes, (int, float)) and math.isfinite(minutes) and minutes > 0):
        raise ValueError(f"minutes must be a number > 0, got minutes={minutes!r}")
    env, seed, learning = playback_env(agent, seed, desire, learning)
    steps_per_second = env.config.steps_per_second
    T = steps_per_batch(BATCH_SECONDS, steps_per_second)
    batches = total_steps(minutes, steps_per_second, T) // T
    R = agent.num_runs
    collector = Collector(env, agent, frames_per_batch=R * T, total_frames=-1,
                          auto_register_policy_transforms=False, track_traj_ids=False)
    totals = np.zeros((3, R))
    try:
        stream = iter(collector)
        for _ in range(batches):
            batch = next(stream)
            if learning:
                agent.learn(batch)
            reward, green, red = batch_outcome(batch.get("next"))
            totals += np.stack([reward.sum(1), green.sum(1), red.sum(1)])
    finally:
        collector.shutdown()
    seconds = batches * T / steps_per_second
    return EvalResult(
        arm=agent.config.get("arm", "?"), kind=agent.kind, run_ids=list(agent.run_ids),
        seed=seed, minutes=seconds / 60, learning=learning,
        desire=None if desire is None else (float(desire[0]), float(desire[1])),
        reward_per_s=totals[0] / seconds, green_per_s=totals[1] / seconds,
        red_per_s=totals[2] / seconds,
    )


def eval_command(path: str, minutes: float, seed: int | None, learning: bool,
                 desire: Sequence[float] | None, runs: Sequence[int] | None = None,
                 device: str = "cpu") -> list[EvalResult]:
    """``neorl-torch eval``: every arm at ``path``, one summary line each."""
    from neorl_torch.config import ConfigError
    from neorl_torch.playback import read_agents, saved_agent_class

    torch.set_num_threads(1)
    results = []
    for payloads in read_agents(path, runs):
        kind = payloads[0]["config"]["kind"]
        if desire is not None and kind != "neorl":
            raise ConfigError(
                f"--desire re-values neoRL agents only; {payloads[0]['path']} holds a {kind} "
                f"agent, which learned its values from reward"
            )
        agent = saved_agent_class(kind)(payloads, device=device)
        if learning and not agent.can_learn:
            print(f"note: {payloads[0]['path']} holds a {kind} agent without its learner state "
                  f"(target networks, optimizer; agent file version "
                  f"{payloads[0]['version']}): it acts without learning; run its study again "
                  f"with save_agents: true to save agents that keep learning")
        result = evaluate(agent, minutes, seed, learning, desire)
        print(result.summary())
        results.append(result)
    return results
