"""Arms of a comparison study: one interface for neoRL variants and every baseline.

An *arm* is a learner kind with its parameters. Running an arm means running a batch of its
independent runs (a *chunk*: run ids, a seed, a game-time budget, one world config) and handing back
each run's reward in 0.2 s bins of game time. Every kind registers a runner function in
:data:`ARM_KINDS`; the study runner only ever calls :func:`run_chunk`.

A runner must: build one fresh world per run with ``world_ids=run_ids`` and ``seed=request.seed``
(so run r of an arm is the same whatever chunk it is in), run all runs of the chunk batched,
report progress through ``request.progress`` (game minutes done, per run), write TensorBoard logs
under ``request.tb_dir`` when it is set, and return an :class:`ArmResult`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.envs.config import WaterWorldConfig


@dataclass
class ChunkRequest:
    """What to run: R = len(run_ids) independent runs of one arm.

    Attributes:
        arm (str): the arm's name (for logs).
        kind (str): the arm's kind (a key of :data:`ARM_KINDS`).
        params (dict): the arm's parameters, as its config gives them (the kind validates them).
        run_ids (list[int]): which runs.
        seed (int): the arm's seed; run r draws from (seed, r).
        minutes (float): game minutes per run.
        world (WaterWorldConfig): the environment.
        work_dir (Path, optional): a folder the runner may use for checkpoints of this chunk.
        tb_dir (Path, optional): TensorBoard folder for this chunk; None for no logs.
        progress (callable, optional): ``progress(minutes_done)`` with game minutes per run.
        threads (int): CPU threads the runner may use.
    """

    arm: str
    kind: str
    params: dict[str, Any]
    run_ids: list[int]
    seed: int
    minutes: float
    world: WaterWorldConfig = field(default_factory=WaterWorldConfig)
    work_dir: Path | None = None
    tb_dir: Path | None = None
    progress: Callable[[float], None] | None = None
    threads: int = 1


@dataclass
class ArmResult:
    """What a chunk produced.

    Attributes:
        rewards (ndarray, [R, nbins] float64): reward per run summed in 0.2 s bins.
        green, red (ndarray, [R, nbins'] int): catches per run in coarser bins (optional).
        agent_steps_per_second (float): R x steps / wall seconds of the chunk.
        wall_seconds (float): wall time of the chunk.
    """

    rewards: np.ndarray
    agent_steps_per_second: float
    wall_seconds: float
    green: np.ndarray | None = None
    red: np.ndarray | None = None


#: kind -> "module:function" of its runner, imported when first used.
ARM_KINDS: dict[str, str] = {
    "neorl": "neorl_torch.arms:run_neorl",
    "dqn": "baselines.dqn:run",
    "linear-q": "baselines.linear_q:run",
    "random": "baselines.scripted:run_random",
    "chase": "baselines.scripted:run_chase",
}


def runner(kind: str) -> Callable[[ChunkRequest], ArmResult]:
    """The runner function of an arm kind."""
    if kind not in ARM_KINDS:
        raise ValueError(f"arm kind must be one of {sorted(ARM_KINDS)}, got kind={kind!r}")
    module, name = ARM_KINDS[kind].split(":")
    return getattr(importlib.import_module(module), name)


def validate_params(kind: str, params: dict[str, Any], where: str) -> None:
    """Check an arm's parameters without running it (each kind's ``validate`` if it has one)."""
    module, _ = ARM_KINDS[kind].split(":") if kind in ARM_KINDS else (None, None)
    if module is None:
        raise ValueError(f"{where}.kind must be one of {sorted(ARM_KINDS)}, got kind={kind!r}")
    check = getattr(importlib.import_module(module), f"validate_{kind.replace('-', '_')}", None)
    if check is not None:
        check(params, where)


def run_chunk(request: ChunkRequest) -> ArmResult:
    """Run one chunk of an arm."""
    return runner(request.kind)(request)


# ---------------------------------------------------------------------- the neoRL arm
def _neorl_config(params: dict[str, Any], where: str) -> Any:
    from neorl_torch.config import AgentConfig, ConfigError, from_dict

    allowed = {"agent", "batch_seconds", "desire_after_minutes"}
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise ConfigError(f"unknown key {where}.{unknown[0]}; allowed: {sorted(allowed)}")
    agent = from_dict(AgentConfig, params.get("agent") or {}, f"{where}.agent")
    agent.validate(f"{where}.agent")
    return agent


def validate_neorl(params: dict[str, Any], where: str) -> None:
    """Check a neoRL arm's parameters.

    They are ``agent`` (AgentConfig fields), ``batch_seconds`` and ``desire_after_minutes``
    (latent learning: desire nothing until then).
    """
    from neorl_torch.config import ConfigError

    _neorl_config(params, where)
    after = params.get("desire_after_minutes")
    if after is not None and not (isinstance(after, (int, float)) and after >= 0):
        raise ConfigError(f"{where}.desire_after_minutes must be a number >= 0, got {after!r}")


def run_neorl(request: ChunkRequest) -> ArmResult:
    """Run a chunk of neoRL agents with :class:`~neorl_torch.training.NeoRLTrainer`."""
    import dataclasses

    from neorl_torch.config import TrainConfig
    from neorl_torch.training import NeoRLTrainer

    params = request.params
    agent = _neorl_config(params, request.arm)
    config = TrainConfig(
        name=request.arm.replace("/", "-") or "neorl",
        runs=len(request.run_ids),
        minutes=request.minutes,
        seed=request.seed,
        batch_seconds=params.get("batch_seconds", 0.2),
        env=dataclasses.asdict(request.world),
        agent=agent,
        threads=request.threads,
    )
    desire = list(agent.desire)
    after = params.get("desire_after_minutes")
    steps_per_minute = 60 * request.world.steps_per_second
    last_report = [0.0]

    def on_phase(trainer: NeoRLTrainer, step: int) -> None:
        if after is not None:
            # Latent learning: no desire (no purposive behaviour) until the phase ends.
            trainer.agent.set_desire([0.0, 0.0] if step < after * steps_per_minute else desire)
        minutes = step / steps_per_minute
        if request.progress is not None and minutes - last_report[0] >= 0.05:
            request.progress(minutes)
            last_report[0] = minutes

    trainer = NeoRLTrainer(
        config,
        request.work_dir,
        run_ids=request.run_ids,
        tensorboard=request.tb_dir is not None,
        progress=False,
        on_phase=on_phase,
        tb_dir=request.tb_dir,
    )
    result = trainer.train()
    if request.progress is not None:
        request.progress(request.minutes)
    return ArmResult(
        rewards=result.rewards,
        agent_steps_per_second=result.agent_steps_per_second,
        wall_seconds=result.wall_seconds,
        green=result.green,
        red=result.red,
    )
