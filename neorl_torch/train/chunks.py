"""A chunk of an arm: what a study asks a learner to run, and what the learner hands back.

An *arm* is a learner kind with its parameters. Running an arm means running a batch of its
independent runs (a *chunk*: run ids, a seed, a game-time budget, one world config) and handing back
each run's reward in 0.2 s bins of game time. Every kind has a runner function
(:data:`neorl_torch.studies.arms.ARM_KINDS`); the study runner only ever calls
:func:`neorl_torch.studies.arms.run_chunk`.

A runner must: build one fresh world per run with ``world_ids=run_ids`` and ``seed=request.seed``
(so run r of an arm is the same whatever chunk it is in), run all runs of the chunk batched,
report progress through ``request.progress`` (game minutes done, per run), write logs (with
``request.logger``) under ``request.tb_dir`` when it is set, or keep them in memory for the driver
when ``request.keep_logs`` is set, hand back each run's saved agent when ``request.save_agents``
is set (learning kinds), and return an :class:`ArmResult`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.config import ConfigError
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.tasks import TASKS, WorldConfig


class ChunksFailedError(RuntimeError):
    """Chunks of a study failed (each named on stderr); the other chunks' runs are saved."""


@dataclass
class ChunkRequest:
    """What to run: R = len(run_ids) independent runs of one arm.

    Attributes:
        arm (str): the arm's name (for logs).
        kind (str): the arm's kind (a built-in name, a registered name or an import path;
            :func:`neorl_torch.studies.arms.resolve_kind`).
        params (dict): the arm's parameters, as its config gives them (the kind validates them).
        run_ids (list[int]): which runs.
        seed (int): the arm's seed; run r draws from (seed, r).
        minutes (float): game minutes per run.
        world (WaterWorldConfig or WaterMazeConfig): the world of ``task``.
        work_dir (Path, optional): a folder the runner may use for checkpoints of this chunk.
        tb_dir (Path, optional): log folder for this chunk; None for no logs.
        progress (callable, optional): ``progress(minutes_done)`` with game minutes per run.
        threads (int): CPU threads the runner may use.
        task (str): ``"waterworld"`` (``world`` is a WaterWorldConfig) or ``"watermaze"``
            (``world`` is a WaterMazeConfig); see :mod:`neorl_torch.envs.tasks`.
        logger (str): ``"tensorboard"``, ``"csv"`` or ``"wandb"`` (torchrl's loggers).
        keep_logs (bool): log into a :class:`~neorl_torch.train.logs.MemoryLogger` and hand the
            records back in ``ArmResult.logs`` (for a driver that writes them), not to tb_dir.
        save_agents (bool): hand back every run's learned state in ``ArmResult.agents``.
        save_replay (bool): with ``save_agents``, DQN agents keep their replay too (for
            continued learning exactly where the run stopped; docs/agent-files.md).
        device (str, optional): torch device of DQN and of neoRL's torch backend (None: the
            arm's own setting, the CPU by default).
    """

    arm: str
    kind: str
    params: dict[str, Any]
    run_ids: list[int]
    seed: int
    minutes: float
    world: WorldConfig = field(default_factory=WaterWorldConfig)
    work_dir: Path | None = None
    tb_dir: Path | None = None
    progress: Callable[[float], None] | None = None
    threads: int = 1
    task: str = "waterworld"
    logger: str = "tensorboard"
    keep_logs: bool = False
    save_agents: bool = False
    device: str | None = None
    save_replay: bool = False


@dataclass
class ArmResult:
    """What a chunk produced.

    Attributes:
        rewards (ndarray, [R, nbins] float64): reward per run summed in 0.2 s bins.
        green, red (ndarray, [R, nbatches] int): per run and collector batch, the green and red
            creeps caught; on the water maze green are the platform reaches and red are 0
            (:func:`~neorl_torch.train.recorder.batch_outcome`, the same for every arm).
        agent_steps_per_second (float): R x steps / wall seconds of the chunk.
        wall_seconds (float): wall time of the chunk.
        metrics (dict[str, ndarray [R]]): further per-run figures of the task (e.g. the water
            maze's escape latency), shown in the study's table.
        agents (list of dict, optional): one saved-agent payload per run, in run order
            (:mod:`neorl_torch.train.agent_file`), when the request asked for them.
        logs (list, optional): the chunk's log records
            (:class:`~neorl_torch.train.logs.MemoryLogger`) when the request kept them in memory.
        trials (list of ndarray, optional): water maze: per run, the latency (s) of every trial
            in the order they ended, a timed-out trial counting its length (the Morris
            convention), for the escape-latency-by-trial figure.
        reference_code (list of str): what of the chunk ran its reference code, not its compiled
            twin, and why, one ``"component: reason"`` each (:mod:`neorl_torch.compiled`; set
            by the study's :func:`~neorl_torch.studies.arms.run_chunk`).
    """

    rewards: np.ndarray
    agent_steps_per_second: float
    wall_seconds: float
    green: np.ndarray | None = None
    red: np.ndarray | None = None
    metrics: dict[str, np.ndarray] = field(default_factory=dict)
    agents: list[dict[str, Any]] | None = None
    logs: list[Any] | None = None
    trials: list[np.ndarray] | None = None
    reference_code: list[str] = field(default_factory=list)


def check_task(task: str, supported: tuple[str, ...], what: str, where: str) -> None:
    """Raise ConfigError unless ``task`` is one ``what`` (e.g. "kind 'chase'") supports.

    Called by the arms' ``validate_*`` hooks, so a study is refused before any run starts.
    """
    if task not in TASKS:
        raise ConfigError(f"{where}: task must be one of {list(TASKS)}, got task={task!r}")
    if task not in supported:
        raise ConfigError(
            f"{where}: {what} runs on task {' or '.join(map(repr, supported))} only, got "
            f"task={task!r}"
        )
