"""The recorder of a chunk: bins, catch counts, progress and TensorBoard scalars, batch by batch.

:class:`Recorder` bins the true game reward of every step in 0.2 s bins
(:class:`~neorl_torch.train.metrics.RewardBinner`), counts catches per collector batch, reports
progress about every 0.05 game minutes, writes TensorBoard tags against game steps and builds the
:class:`~neorl_torch.train.chunks.ArmResult`.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from neorl_torch import keys
from neorl_torch.envs.engine import KIND_GREEN, KIND_RED
from neorl_torch.envs.watermaze import REACHED, TRIAL_STEPS, late_escape_latency, record_escapes
from neorl_torch.train.chunks import ArmResult, ChunkRequest
from neorl_torch.train.metrics import BIN_SECONDS, RewardBinner, steps_per_bin_for

#: Game minutes between two ``request.progress`` calls.
PROGRESS_EVERY_MINUTES = 0.05
#: Game seconds per collector batch and between two TensorBoard points (the trainer's defaults).
BATCH_SECONDS = 0.2


def batch_outcome(next_td: TensorDictBase) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True game reward, green and red catches per step of a ``("next", ...)`` batch [R, T].

    The water maze has no creeps: its "green" are the platform reaches, its "red" are 0.
    """
    reward = next_td.get(keys.REWARD).reshape(next_td.shape).numpy().astype(np.float64)
    if REACHED in next_td.keys():
        green = next_td.get(REACHED).numpy().astype(np.int64)
        return reward, green, np.zeros_like(green)
    caught = next_td.get(keys.CAUGHT)
    kind = next_td.get(keys.CONTACT_KIND)
    green = (caught & (kind == KIND_GREEN)).sum(-1).numpy()
    red = (caught & (kind == KIND_RED)).sum(-1).numpy()
    return reward, green, red


def total_steps(request: ChunkRequest, steps_per_batch: int) -> int:
    """Game steps of the chunk, rounded up to whole batches (as the neoRL trainer does)."""
    steps = request.minutes * 60 * request.world.steps_per_second
    return max(1, math.ceil(steps / steps_per_batch - 1e-9)) * steps_per_batch


class Recorder:
    """Bins, catch counts, progress and TensorBoard scalars of one chunk, batch by batch.

    On the water maze (``request.task == "watermaze"``) it also keeps (game second, escape
    latency) of every platform reach and reports, as the neoRL arm does,
    ``metrics["escape_latency_s"]``: per run, the mean escape latency (s) of the trials that end
    in the last 10 % of game time (NaN if none).

    Args:
        request (ChunkRequest): the chunk (its progress callback, tb_dir, world).
        hyperparameters (dict): written once to TensorBoard as a table.
    """

    def __init__(self, request: ChunkRequest, hyperparameters: dict[str, Any]) -> None:
        self.request = request
        self.num_runs = len(request.run_ids)
        self.world = request.world
        self.binner = RewardBinner(self.num_runs, steps_per_bin_for(BIN_SECONDS, self.world.dt))
        self.step = 0
        self._green: list[np.ndarray] = []
        self._red: list[np.ndarray] = []
        self.maze = request.task == "watermaze"
        self.escapes: list[list[tuple[float, float]]] = [[] for _ in range(self.num_runs)]
        self._last_progress = 0.0
        self.logger = None
        if request.tb_dir is not None:
            from neorl_torch.train.tb import TBLogger

            self.logger = TBLogger(request.tb_dir)
            self.logger.hyperparameters(
                {"arm": request.arm, "kind": request.kind, "run_ids": str(request.run_ids),
                 "seed": request.seed, "minutes": request.minutes, **hyperparameters}
            )
        self._t_start = self._t_log = time.perf_counter()
        self._steps_at_log = 0

    def start(self) -> None:
        """Start the wall clock (call right before the loop)."""
        self._t_start = self._t_log = time.perf_counter()

    def record(
        self,
        next_td: TensorDictBase,
        losses: dict[str, float] | None = None,
        learner_reward: torch.Tensor | None = None,
    ) -> None:
        """Take one batch.

        Args:
            next_td: the batch's ``("next", ...)`` TensorDict [R, T] (true game reward, catches).
            losses: loss figures of the batch, logged under ``losses/`` unless they carry a
                namespace of their own (``charts/epsilon``).
            learner_reward (Tensor, [R, T] or [R, T, 1], optional): the reward the learner saw,
                logged as ``charts/learner_reward_per_s``; the bins always hold the game's.
        """
        reward, green, red = batch_outcome(next_td)
        T = reward.shape[1]
        if self.maze:  # green are the platform reaches
            record_escapes(self.escapes, green, next_td.get(TRIAL_STEPS).numpy(), self.step,
                           self.world.dt)
        self.binner.update(reward)
        self._green.append(green.sum(axis=1, keepdims=True))
        self._red.append(red.sum(axis=1, keepdims=True))
        self.step += T
        minutes = self.step / 60 / self.world.steps_per_second
        if self.request.progress is not None and (
            minutes - self._last_progress >= PROGRESS_EVERY_MINUTES - 1e-9
        ):
            self.request.progress(minutes)
            self._last_progress = minutes
        if self.logger is not None:
            now = time.perf_counter()
            seconds = T * self.world.dt
            wall = now - self._t_log
            metrics = {
                "charts/proficiency": reward.sum(axis=1).mean() / seconds,
                "charts/green_per_s": green.sum(axis=1).mean() / seconds,
                "charts/red_per_s": red.sum(axis=1).mean() / seconds,
                "time/agent_steps_per_s": (
                    self.num_runs * (self.step - self._steps_at_log) / wall
                    if wall > 0
                    else math.nan
                ),
            }
            if learner_reward is not None:
                metrics["charts/learner_reward_per_s"] = (
                    learner_reward.reshape(reward.shape).sum(-1).mean().item() / seconds
                )
            # Loss figures go under losses/ unless they carry their own namespace.
            metrics.update({k if "/" in k else f"losses/{k}": v for k, v in (losses or {}).items()})
            self.logger.scalars(metrics, self.step)
            self._t_log, self._steps_at_log = now, self.step

    def result(self) -> ArmResult:
        """The chunk's result; closes the TensorBoard writer."""
        wall = time.perf_counter() - self._t_start
        if self.logger is not None:
            self.logger.close()
            self.logger = None
        if self.request.progress is not None and self._last_progress < self.request.minutes:
            self.request.progress(self.request.minutes)
            self._last_progress = self.request.minutes
        metrics = {}
        if self.maze:
            metrics["escape_latency_s"] = late_escape_latency(
                {"escapes": self.escapes}, self.num_runs, self.request.minutes * 60
            )
        return ArmResult(
            rewards=np.array(self.binner.bins),
            agent_steps_per_second=self.num_runs * self.step / wall if wall > 0 else math.nan,
            wall_seconds=wall,
            green=np.concatenate(self._green, axis=1),
            red=np.concatenate(self._red, axis=1),
            metrics=metrics,
        )
