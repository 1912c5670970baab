"""The episode loop: R copies of a Gymnasium env, one per run, driven by a batched learner.

Run r's env is seeded once from ``SeedSequence(seed, spawn_key=(r,))`` and then keeps its own
random stream across episodes and phases, so run r's results depend on (seed, r) only. All runs
act in one batched call per step; a run that has finished its episodes waits (it neither steps
nor learns) until the others have finished theirs.

An episode ends when the env terminates, when it truncates (its time limit), or, with a ``goal``,
when the observation enters the goal region. With a goal the reward is the goal's own (0 on the
step that reaches it, -1 on every other: Mountain Car's and Acrobot's rule), so the reward-driven
learners are told of the new goal the only way they can be; an env's own termination outside the
goal region then ends the episode as a failure.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from neorl_torch.gymnav.envs import Task, make_env


@dataclass
class Episodes:
    """What a phase recorded, per run and episode.

    Attributes:
        steps (ndarray [R, E] int): steps of each episode.
        reached (ndarray [R, E] bool): whether the episode ended in the goal (env termination,
            or the goal region when one was given), not by the time limit.
        returns (ndarray [R, E] float): the sum of the rewards the learners saw.
    """

    steps: np.ndarray
    reached: np.ndarray
    returns: np.ndarray


def env_seed(seed: int, run: int) -> int:
    """Run r's env seed, from (seed, r) only."""
    return int(np.random.SeedSequence(seed, spawn_key=(run,)).generate_state(1)[0])


class EpisodeLoop:
    """R env copies of a task, with their state carried from phase to phase.

    Args:
        task (Task): the env and its settings.
        num_runs (int): R.
        seed (int): the study's seed.
        max_episode_steps (int, optional): overrides the task's episode limit.
    """

    def __init__(self, task: Task, num_runs: int, seed: int,
                 max_episode_steps: int | None = None) -> None:
        self.task = task
        self.envs = [make_env(task, max_episode_steps) for _ in range(num_runs)]
        self.num_runs = num_runs
        self.num_actions = int(self.envs[0].action_space.n)
        self.observation_space = self.envs[0].observation_space
        self._obs = torch.stack([
            torch.as_tensor(env.reset(seed=env_seed(seed, r))[0], dtype=torch.float32)
            for r, env in enumerate(self.envs)
        ])

    def run(self, learner, episodes: int,
            goal: Callable[[torch.Tensor], torch.Tensor] | None = None) -> Episodes:
        """Run every run for ``episodes`` episodes; the learner acts and learns on every step.

        Args:
            learner: a learner of :mod:`neorl_torch.gymnav.learners`.
            episodes (int): episodes per run, >= 1.
            goal (callable, optional): observations [R, d] -> BoolTensor [R], the goal region
                (None: the env's own goal and reward).
        """
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
        R = self.num_runs
        steps = np.zeros((R, episodes), dtype=np.int64)
        reached = np.zeros((R, episodes), dtype=bool)
        returns = np.zeros((R, episodes))
        done = np.zeros(R, dtype=np.int64)  # episodes finished per run
        length = np.zeros(R, dtype=np.int64)
        total = np.zeros(R)
        while (done < episodes).any():
            active = torch.from_numpy(done < episodes)
            actions = learner.act(self._obs)
            next_obs = self._obs.clone()
            rewards = torch.zeros(R)
            terminated = torch.zeros(R, dtype=torch.bool)
            ended = np.zeros(R, dtype=bool)
            for r in np.flatnonzero(active.numpy()):
                obs, reward, term, trunc, _ = self.envs[r].step(int(actions[r]))
                next_obs[r] = torch.as_tensor(obs, dtype=torch.float32)
                rewards[r], terminated[r] = float(reward), bool(term)
                ended[r] = term or trunc
            if goal is not None:
                in_goal = goal(next_obs) & active
                rewards = torch.where(in_goal, 0.0, -1.0)
                success = in_goal.numpy()
                ended |= success
                terminated = in_goal | terminated
            else:
                success = terminated.numpy().copy()
            learner.learn(self._obs, actions, rewards, next_obs, terminated, active)
            act = active.numpy()
            length += act
            total += rewards.numpy() * act
            self._obs = next_obs
            restarted = np.flatnonzero(ended & act)
            if restarted.size:
                self._obs = next_obs.clone()  # a new tensor: learners' caches see the change
            for r in restarted:
                e = done[r]
                steps[r, e], reached[r, e], returns[r, e] = length[r], success[r], total[r]
                done[r] += 1
                length[r], total[r] = 0, 0.0
                self._obs[r] = torch.as_tensor(self.envs[r].reset()[0], dtype=torch.float32)
        if hasattr(learner, "flush"):
            learner.flush()
        return Episodes(steps, reached, returns)

    def close(self) -> None:
        """Close every env."""
        for env in self.envs:
            env.close()
