"""Score a learner that owns its training loop: game time, 0.2 s reward bins, a study's worlds.

A learner with a loop of its own (Stable-Baselines3's ``learn``, a CleanRL script) steps a
Gymnasium env; :class:`ScoredRuns` hands it the env of each run of a chunk, wrapped so that every
game step it takes is scored exactly as the built-in arms' steps are: the true game reward
summed in 0.2 s bins of game time, green and red catches per 0.2 s batch, progress in game
minutes, the same TensorBoard tags (:class:`~neorl_torch.train.recorder.Recorder`, fed by this
module), and at the end the chunk's :class:`~neorl_torch.train.chunks.ArmResult`, which the study
runner writes as run files. Each run's world is the one a built-in arm's run r meets: world id r,
seeded with the arm's seed (as ``WaterWorldTorchEnv(R, seed=request.seed,
world_ids=request.run_ids)``), whatever seed the learner passes to ``reset``.

- :meth:`ScoredRuns.env` is a single :class:`~neorl_torch.envs.WaterWorldEnv` of run i, for a
  learner that trains runs one after another;
- :meth:`ScoredRuns.vector_env` is a :class:`~neorl_torch.envs.WaterWorldVectorEnv` of all R runs
  in lock step.

Only the first ``request.minutes`` of game time of a run are scored; steps after that (a learner
whose updates round its budget up) pass through unscored. The first ``reset`` of a run's env
seeds its world; a later ``reset`` (a learner that cuts the continuing task into episodes)
respawns the board from the world's stream and game time runs on: the built-in arms never
reset. The bins of a batch enter the chunk's recorder once every run has played it, so with runs
trained one after another the TensorBoard points come during the last run.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper

from neorl_torch.envs.waterworld import WaterWorldEnv, WaterWorldVectorEnv
from neorl_torch.train.chunks import ArmResult, ChunkRequest, check_task
from neorl_torch.train.clock import steps_per_batch, total_steps
from neorl_torch.train.recorder import BATCH_SECONDS, PROGRESS_EVERY_MINUTES, Recorder


class ScoredRuns:
    """The scores of the R runs of a chunk, played through the envs it hands out.

    Args:
        request (ChunkRequest): the chunk (runs, seed, game minutes, world, logs, progress);
            task ``waterworld`` only.
        hyperparameters (dict, optional): written once to the chunk's logs, beside the arm,
            kind, runs, seed and minutes.

    Attributes:
        steps_per_run (int): game steps scored per run: ``request.minutes`` rounded up to whole
            0.2 s batches.
        steps (ndarray, [R] int): game steps scored so far per run.
    """

    def __init__(self, request: ChunkRequest, hyperparameters: dict[str, Any] | None = None
                 ) -> None:
        check_task(request.task, ("waterworld",), "a learner scored by ScoredRuns",
                   f"arm {request.arm!r}")
        self.request = request
        R = len(request.run_ids)
        sps = request.world.steps_per_second
        self.batch_steps = steps_per_batch(BATCH_SECONDS, sps)  # 10 game steps = 0.2 s
        self.steps_per_run = total_steps(request.minutes, sps, self.batch_steps)
        # The chunk's recorder takes whole batches of all runs; progress is reported here, per
        # run as the runs advance (one after another, or together).
        self.recorder = Recorder.for_chunk(dataclasses.replace(request, progress=None),
                                           hyperparameters or {})
        self.steps = np.zeros(R, dtype=np.int64)
        self._reward = np.zeros((R, self.steps_per_run), dtype=np.float64)
        self._green = np.zeros((R, self.steps_per_run), dtype=np.int64)
        self._red = np.zeros((R, self.steps_per_run), dtype=np.int64)
        self._batches_fed = 0
        self._last_progress = 0.0
        self._started = time.perf_counter()
        self.recorder.start()

    # ------------------------------------------------------------------ envs
    def env(self, index: int) -> ScoredEnv:
        """The env of run ``request.run_ids[index]``: its world, every step scored."""
        R = len(self.request.run_ids)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) \
                or not 0 <= index < R:
            raise ValueError(f"index must be an integer in 0..{R - 1} (a position in "
                             f"run_ids={self.request.run_ids}), got index={index!r}")
        world = WaterWorldEnv(world_index=self.request.run_ids[index], config=self.request.world)
        return ScoredEnv(world, self, int(index))

    def vector_env(self) -> ScoredVectorEnv:
        """All R runs as one Gymnasium vector env (world b is run ``run_ids[b]``), scored."""
        worlds = WaterWorldVectorEnv(len(self.request.run_ids), config=self.request.world,
                                     world_ids=self.request.run_ids)
        return ScoredVectorEnv(worlds, self)

    # ------------------------------------------------------------------ scoring
    def record(self, runs: np.ndarray, reward: np.ndarray, green: np.ndarray,
               red: np.ndarray) -> None:
        """Score one game step of the runs at positions ``runs`` ([k] int; the rest [k]).

        Runs whose budget is spent are skipped.
        """
        at = self.steps[runs]
        live = at < self.steps_per_run
        runs, at = runs[live], at[live]
        self._reward[runs, at] = reward[live]
        self._green[runs, at] = green[live]
        self._red[runs, at] = red[live]
        self.steps[runs] += 1
        if (self.steps.min() // self.batch_steps) > self._batches_fed:
            self._feed()
        done = self.steps.mean() / 60 / self.request.world.steps_per_second
        if self.request.progress is not None and \
                done - self._last_progress >= PROGRESS_EVERY_MINUTES - 1e-9:
            self.request.progress(done)
            self._last_progress = done

    def _feed(self) -> None:
        """Hand the recorder every batch that all runs have played."""
        T = self.batch_steps
        ready = int(self.steps.min() // T)
        wall = time.perf_counter() - self._started
        speed = float(self.steps.sum() / wall) if wall > 0 else math.nan
        for batch in range(self._batches_fed, ready):
            span = slice(batch * T, (batch + 1) * T)
            # The learner's own speed (agent-steps per wall second since the chunk started):
            # the recorder's would time the moment a batch is handed over, not played.
            self.recorder.record_outcome(self._reward[:, span], self._green[:, span],
                                         self._red[:, span],
                                         losses={"time/agent_steps_per_s": speed})
        self._batches_fed = ready

    @property
    def done(self) -> bool:
        """Whether every run has played its game minutes."""
        return bool((self.steps >= self.steps_per_run).all())

    def result(self) -> ArmResult:
        """The chunk's result, once every run has played its game minutes; closes the logs.

        Raises:
            RuntimeError: naming the runs that played less (a learner that stopped early).
        """
        if not self.done:
            short = [f"run {self.request.run_ids[i]}: {int(self.steps[i])} steps"
                     for i in np.flatnonzero(self.steps < self.steps_per_run)]
            raise RuntimeError(
                f"arm {self.request.arm!r}: every run must play {self.steps_per_run} game steps "
                f"({self.request.minutes:g} game minutes) before its result, got "
                f"{', '.join(short)}"
            )
        result = self.recorder.result()
        wall = time.perf_counter() - self._started
        if self.request.progress is not None and self._last_progress < self.request.minutes:
            self.request.progress(self.request.minutes)
        return dataclasses.replace(
            result, wall_seconds=wall,
            agent_steps_per_second=float(self.steps.sum() / wall) if wall > 0 else math.nan)


class ScoredEnv(gym.Wrapper):
    """A run's WaterWorld env whose every game step is scored in its :class:`ScoredRuns`.

    The first ``reset`` seeds the world with the arm's seed (``seed=`` is ignored: the world
    is the study's); later resets respawn the board and game time runs on.
    """

    def __init__(self, env: WaterWorldEnv, scores: ScoredRuns, index: int) -> None:
        super().__init__(env)
        self.scores = scores
        self.index = np.array([index])
        self._seeded = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the run's world (its first reset with the arm's seed)."""
        seed = None if self._seeded else self.scores.request.seed
        self._seeded = True
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One game step, scored."""
        if not self._seeded:
            raise RuntimeError("reset the env before the first step (it seeds the run's world)")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.scores.record(self.index, np.array([reward]), np.array([info["green_caught"]]),
                           np.array([info["red_caught"]]))
        return obs, reward, terminated, truncated, info


class ScoredVectorEnv(VectorWrapper):
    """All runs of a :class:`ScoredRuns` as one vector env, every game step of every world scored.

    As :class:`ScoredEnv`: the first ``reset`` seeds the worlds with the arm's seed. The worlds
    have no time limit (the task is continuing), so no step is spent on an autoreset.
    """

    def __init__(self, env: WaterWorldVectorEnv, scores: ScoredRuns) -> None:
        super().__init__(env)
        self.scores = scores
        self._all = np.arange(env.num_envs)
        self._seeded = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the worlds (the first reset with the arm's seed)."""
        if not self._seeded and not (options and "reset_mask" in options):
            seed = self.scores.request.seed
            self._seeded = True
        else:
            seed = None
        return self.env.reset(seed=seed, options=options)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """One game step of every world, scored."""
        if not self._seeded:
            raise RuntimeError("reset the env before the first step (it seeds the runs' worlds)")
        obs, reward, terminated, truncated, info = self.env.step(actions)
        self.scores.record(self._all, reward, info["green_caught"], info["red_caught"])
        return obs, reward, terminated, truncated, info
