"""The one recorder of every arm: bins, catches, progress, task metrics and TensorBoard scalars.

:class:`Recorder` takes each collector batch's ``("next", ...)`` TensorDict, of the neoRL trainer
and of every baseline alike. It bins the true game reward of every step in 0.2 s bins
(:class:`~neorl_torch.train.metrics.RewardBinner`), counts green and red per batch
(:func:`batch_outcome`), keeps the water maze's escape latencies
(:class:`~neorl_torch.envs.watermaze.EscapeLog`), reports progress about every 0.05 game minutes,
writes the same TensorBoard tags against game steps for every arm and builds the
:class:`~neorl_torch.train.chunks.ArmResult`.

TensorBoard tags: ``charts/proficiency`` (R/s), ``charts/green_per_s``, ``charts/red_per_s``,
``time/agent_steps_per_s``, ``charts/learner_reward_per_s`` (where the learner's reward differs
from the game's) and the learner's figures under ``losses/`` (unless they name their own
namespace, as ``charts/epsilon``), each the mean over the batches since the last point.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from neorl_torch import keys
from neorl_torch.envs.engine import KIND_GREEN, KIND_RED
from neorl_torch.envs.watermaze import REACHED, TRIAL_STEPS, EscapeLog
from neorl_torch.train.chunks import ArmResult, ChunkRequest
from neorl_torch.train.clock import BATCH_SECONDS as BATCH_SECONDS  # the baselines' batch
from neorl_torch.train.metrics import BIN_SECONDS, RewardBinner, steps_per_bin_for

#: Game minutes between two progress reports.
PROGRESS_EVERY_MINUTES = 0.05


def batch_outcome(next_td: TensorDictBase) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True game reward, green and red per step of a ``("next", ...)`` batch [R, T].

    On WaterWorld, green and red are the creeps of each kind caught. On the water maze, which
    has no creeps, green are the platform reaches and red are 0 (for every arm).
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


class Recorder:
    """Bins, catch counts, progress, task metrics and TensorBoard scalars of R runs, batch by batch.

    On the water maze it also keeps the escape latency of every platform reach and reports
    ``metrics["escape_latency_s"]``: per run, the mean escape latency (s) of the trials that end
    in the last 10 % of game time (NaN if none).

    Args:
        num_runs (int): R.
        steps_per_second (int): the task's game steps per second.
        minutes (float): game minutes per run (for the last progress report and the metrics).
        task (str): ``"waterworld"`` or ``"watermaze"``.
        progress (callable, optional): ``progress(minutes_done)``, game minutes per run.
        tb_dir (Path, optional): log folder; None for no logs.
        hyperparameters (dict, optional): written once to the logs (TensorBoard's HParams
            plugin; not on a resume, ``purge_step`` > 0).
        purge_step (int, optional): resuming at this game step: the logs drop later points.
        log_every (int): batches per logged point.
        logger (str): torchrl's logger to write with: ``"tensorboard"``, ``"csv"`` or
            ``"wandb"`` (:mod:`neorl_torch.train.logs`).
    """

    def __init__(
        self,
        num_runs: int,
        steps_per_second: int,
        minutes: float,
        task: str = "waterworld",
        progress: Callable[[float], None] | None = None,
        tb_dir: Any = None,
        hyperparameters: dict[str, Any] | None = None,
        purge_step: int | None = None,
        log_every: int = 1,
        logger: str = "tensorboard",
    ) -> None:
        self.num_runs = num_runs
        self.steps_per_second = steps_per_second
        self.dt = 1.0 / steps_per_second
        self.minutes = minutes
        self.progress = progress
        self.log_every = log_every
        self.binner = RewardBinner(num_runs, steps_per_bin_for(BIN_SECONDS, self.dt))
        self.step = 0
        self.batches = 0
        self._green: list[np.ndarray] = []
        self._red: list[np.ndarray] = []
        self.maze = task == "watermaze"
        self.escapes = EscapeLog(num_runs, self.dt) if self.maze else None
        self._last_progress = 0.0
        self._window: dict[str, list[Any]] = {}
        self.logger: Any = None
        #: The in-memory log (:meth:`keep_log`) whose records :meth:`result` hands back.
        self.memory: Any = None
        if tb_dir is not None:
            self.open_log(tb_dir, hyperparameters, purge_step, logger)
        self._t_start = self._t_log = time.perf_counter()
        self._steps_at_log = 0

    def open_log(self, tb_dir: Any, hyperparameters: dict[str, Any] | None = None,
                 purge_step: int | None = None, logger: str = "tensorboard") -> None:
        """Write logs to ``tb_dir`` from now on (see the class's arguments)."""
        from neorl_torch.train.logs import make_logger

        self.use_log(make_logger(logger, tb_dir, purge_step=purge_step or None),
                     None if purge_step else hyperparameters)

    def keep_log(self, hyperparameters: dict[str, Any] | None = None) -> None:
        """Log into memory from now on; :meth:`result` hands the records back (``logs``)."""
        from neorl_torch.train.logs import MemoryLogger

        self.memory = MemoryLogger()
        self.use_log(self.memory, hyperparameters)

    def use_log(self, logger: Any, hyperparameters: dict[str, Any] | None = None) -> None:
        """Log through ``logger`` (a :mod:`neorl_torch.train.logs` logger) from now on."""
        self.logger = logger
        if hyperparameters is not None:
            self.logger.hyperparameters(hyperparameters)

    @classmethod
    def for_chunk(cls, request: ChunkRequest, hyperparameters: dict[str, Any]) -> Recorder:
        """The recorder of a baseline's chunk (its progress callback, logs, world, task)."""
        values = {"arm": request.arm, "kind": request.kind, "run_ids": str(request.run_ids),
                  "seed": request.seed, "minutes": request.minutes, **hyperparameters}
        recorder = cls(
            len(request.run_ids), request.world.steps_per_second, request.minutes, request.task,
            progress=request.progress, tb_dir=None if request.keep_logs else request.tb_dir,
            hyperparameters=values, logger=request.logger,
        )
        if request.keep_logs:
            recorder.keep_log(values)
        return recorder

    def start(self) -> None:
        """Start the wall clock (call right before the loop)."""
        self._t_start = self._t_log = time.perf_counter()
        self._steps_at_log = self.step

    # ------------------------------------------------------------------ batches
    def record(
        self,
        next_td: TensorDictBase,
        losses: dict[str, float] | None = None,
        learner_reward: torch.Tensor | None = None,
    ) -> None:
        """Take one batch.

        Args:
            next_td: the batch's ``("next", ...)`` TensorDict [R, T] (true game reward, catches).
            losses: the learner's figures of the batch, logged under ``losses/`` unless they
                carry a namespace of their own (``charts/epsilon``); NaN entries are skipped in
                the mean of a TensorBoard point.
            learner_reward (Tensor, [R, T] or [R, T, 1], optional): the reward the learner saw,
                logged as ``charts/learner_reward_per_s``; the bins always hold the game's.
        """
        reward, green, red = batch_outcome(next_td)
        trial_steps = ended = None
        if self.escapes is not None:
            trial_steps = next_td.get(TRIAL_STEPS).numpy()
            if keys.BOARD_RESET in next_td.keys():
                ended = next_td.get(keys.BOARD_RESET).numpy()
        self.record_outcome(reward, green, red, trial_steps, losses, learner_reward, ended)

    def record_outcome(
        self,
        reward: np.ndarray,
        green: np.ndarray,
        red: np.ndarray,
        trial_steps: np.ndarray | None = None,
        losses: dict[str, float] | None = None,
        learner_reward: torch.Tensor | None = None,
        ended: np.ndarray | None = None,
    ) -> None:
        """Take one batch as :func:`batch_outcome` gives it (reward, green, red, each [R, T]).

        For loops that compute the outcome themselves (the trainer's lean loop); the arrays are
        read at once, never kept. ``trial_steps`` ([R, T]) is the water maze's, for its escape
        latencies, and ``ended`` ([R, T], its ``board_reset``) marks every trial that ended,
        timed out or not; the rest as in :meth:`record`.
        """
        T = reward.shape[1]
        if self.escapes is not None:  # green are the platform reaches
            self.escapes.record(green, trial_steps, self.step, ended)
        self.binner.update(reward)
        self._green.append(green.sum(axis=1, keepdims=True))
        self._red.append(red.sum(axis=1, keepdims=True))
        self.step += T
        self.batches += 1
        minutes = self.step / 60 / self.steps_per_second
        if self.progress is not None and (
            minutes - self._last_progress >= PROGRESS_EVERY_MINUTES - 1e-9
        ):
            self.progress(minutes)
            self._last_progress = minutes
        if self.logger is None:
            return
        window = self._window
        window.setdefault("reward", []).append(reward.sum(axis=1))
        window.setdefault("green", []).append(green.sum(axis=1))
        window.setdefault("red", []).append(red.sum(axis=1))
        if learner_reward is not None:
            window.setdefault("learner_reward", []).append(
                learner_reward.reshape(reward.shape).sum(-1).numpy()
            )
        for key, value in (losses or {}).items():
            # Loss figures go under losses/ unless they carry their own namespace.
            window.setdefault(key if "/" in key else f"losses/{key}", []).append(value)
        if self.batches % self.log_every == 0:
            self._log_window()

    def _log_window(self) -> None:
        now = time.perf_counter()
        seconds = (self.step - self._steps_at_log) * self.dt
        wall = now - self._t_log
        window, metrics = self._window, {}
        for name, key in (("charts/proficiency", "reward"), ("charts/green_per_s", "green"),
                          ("charts/red_per_s", "red")):
            metrics[name] = np.sum(window[key], axis=0).mean() / seconds
        metrics["time/agent_steps_per_s"] = (
            self.num_runs * (self.step - self._steps_at_log) / wall if wall > 0 else math.nan
        )
        if "learner_reward" in window:
            metrics["charts/learner_reward_per_s"] = (
                np.sum(window["learner_reward"], axis=0).mean() / seconds
            )
        for key, values in window.items():
            if key not in ("reward", "green", "red", "learner_reward"):
                finite = [v for v in values if not math.isnan(v)]
                metrics[key] = float(np.mean(finite)) if finite else math.nan
        self.logger.scalars(metrics, self.step)
        self._t_log, self._steps_at_log = now, self.step
        self._window = {}

    # ------------------------------------------------------------------ results and state
    @property
    def green(self) -> np.ndarray:
        """Green per run and batch, [R, batches] (int)."""
        return np.concatenate(self._green, axis=1)

    @property
    def red(self) -> np.ndarray:
        """Red per run and batch, [R, batches] (int)."""
        return np.concatenate(self._red, axis=1)

    def metrics(self) -> dict[str, np.ndarray]:
        """The task's per-run figures: the water maze's ``escape_latency_s``."""
        if self.escapes is None:
            return {}
        return {"escape_latency_s": self.escapes.late_mean(self.minutes * 60)}

    def trials(self) -> list[np.ndarray] | None:
        """The water maze's latency of every trial per run, in order (None elsewhere)."""
        if self.escapes is None:
            return None
        return [np.asarray(t, dtype=np.float64) for t in self.escapes.trials]

    def close(self) -> None:
        """Close the logs (a window not yet logged is dropped)."""
        if self.logger is not None:
            self.logger.close()
            self.logger = None

    def result(self, agents: list[dict[str, Any]] | None = None) -> ArmResult:
        """The chunk's result (with the runs' saved agents, if given); closes the logs."""
        wall = time.perf_counter() - self._t_start
        self.close()
        if self.progress is not None and self._last_progress < self.minutes:
            self.progress(self.minutes)
            self._last_progress = self.minutes
        return ArmResult(
            rewards=np.array(self.binner.bins),
            agent_steps_per_second=self.num_runs * self.step / wall if wall > 0 else math.nan,
            wall_seconds=wall,
            green=self.green,
            red=self.red,
            metrics=self.metrics(),
            agents=agents,
            logs=None if self.memory is None else self.memory.records,
            trials=self.trials(),
        )

    def state_dict(self) -> dict[str, Any]:
        """Everything recorded so far, as plain data (for checkpoints)."""
        return {
            "step": self.step,
            "batches": self.batches,
            "binner": self.binner.state_dict(),
            "green": self.green if self._green else None,
            "red": self.red if self._red else None,
            "escapes": None if self.escapes is None else self.escapes.records,
            "escape_trials": None if self.escapes is None else self.escapes.trials,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict`."""
        self.step = state["step"]
        self.batches = state.get("batches", 0)
        self.binner.load_state_dict(state["binner"])
        self._green = [state["green"]] if state["green"] is not None else []
        self._red = [state["red"]] if state["red"] is not None else []
        if self.escapes is not None:
            self.escapes = EscapeLog(self.num_runs, self.dt, state.get("escapes") or None,
                                     state.get("escape_trials") or None)
        self._last_progress = self.step / 60 / self.steps_per_second
        self._steps_at_log = self.step
