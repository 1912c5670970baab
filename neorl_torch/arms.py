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
        task (str): ``"waterworld"`` (``world`` is a WaterWorldConfig) or ``"watermaze"``
            (``world`` is a WaterMazeConfig).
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
    task: str = "waterworld"


@dataclass
class ArmResult:
    """What a chunk produced.

    Attributes:
        rewards (ndarray, [R, nbins] float64): reward per run summed in 0.2 s bins.
        green, red (ndarray, [R, nbins'] int): catches per run in coarser bins (optional).
        agent_steps_per_second (float): R x steps / wall seconds of the chunk.
        wall_seconds (float): wall time of the chunk.
        metrics (dict[str, ndarray [R]]): further per-run figures of the task (e.g. the water
            maze's escape latency), shown in the study's table.
    """

    rewards: np.ndarray
    agent_steps_per_second: float
    wall_seconds: float
    green: np.ndarray | None = None
    red: np.ndarray | None = None
    metrics: dict[str, np.ndarray] = field(default_factory=dict)


#: The tasks a study can run: WaterWorld and the water maze built on its engine.
TASKS = ("waterworld", "watermaze")


def check_task(task: str, supported: tuple[str, ...], what: str, where: str) -> None:
    """Raise ConfigError unless ``task`` is one ``what`` (e.g. "kind 'chase'") supports.

    Called by the arms' ``validate_*`` hooks, so a study is refused before any run starts.
    """
    from neorl_torch.config import ConfigError

    if task not in TASKS:
        raise ConfigError(f"{where}: task must be one of {list(TASKS)}, got task={task!r}")
    if task not in supported:
        raise ConfigError(
            f"{where}: {what} runs on task {' or '.join(map(repr, supported))} only, got "
            f"task={task!r}"
        )


#: kind -> "module:function" of its runner, imported when first used.
ARM_KINDS: dict[str, str] = {
    "neorl": "neorl_torch.arms:run_neorl",
    "dqn": "baselines.dqn:run",
    "linear-q": "baselines.linear_q:run",
    "random": "baselines.scripted:run_random",
    "chase": "baselines.scripted:run_chase",
}


#: Wall time per run and game minute of each kind, relative to neoRL PC+OVC on WaterWorld: the
#: inverse of the agent-steps/s measured per worker with 20-run chunks (neorl-vs-dqn: neoRL
#: 14,170, linear Q 16,130, DQN vector 6,103, DQN NRES 2,124, random 44,263, chase 31,144;
#: latent-watermaze, 10-run chunks: neoRL latent 2,076, neoRL PC 4,226, DQN pixels 649). The
#: study runner starts the costliest chunks first so that no long chunk starts last.
RELATIVE_COST: dict[str, float] = {
    "neorl": 1.0, "neorl-latent": 7.0, "linear-q": 0.9, "dqn-vector": 2.3, "dqn-nres": 6.7,
    "dqn-pixels": 22.0, "random": 0.3, "chase": 0.45,
}


def relative_cost(kind: str, params: dict[str, Any]) -> float:
    """Estimated wall time per run and game minute of an arm (neoRL PC+OVC = 1; 1 if unknown)."""
    if kind == "dqn":
        kind = f"dqn-{params.get('observation', 'vector')}"
    elif kind == "neorl" and params.get("modality") == "latent":
        kind = "neorl-latent"
    return RELATIVE_COST.get(kind, 1.0)


def runner(kind: str) -> Callable[[ChunkRequest], ArmResult]:
    """The runner function of an arm kind."""
    if kind not in ARM_KINDS:
        raise ValueError(f"arm kind must be one of {sorted(ARM_KINDS)}, got kind={kind!r}")
    module, name = ARM_KINDS[kind].split(":")
    return getattr(importlib.import_module(module), name)


def validate_params(
    kind: str, params: dict[str, Any], where: str, task: str = "waterworld"
) -> None:
    """Check an arm's parameters for a task without running it.

    Each kind's ``validate_<kind>(params, where, task)`` hook, if it has one, raises
    :class:`~neorl_torch.config.ConfigError` naming the bad key, or the task the kind cannot
    run on, so a study is refused before any of its runs start.
    """
    module, _ = ARM_KINDS[kind].split(":") if kind in ARM_KINDS else (None, None)
    if module is None:
        raise ValueError(f"{where}.kind must be one of {sorted(ARM_KINDS)}, got kind={kind!r}")
    check = getattr(importlib.import_module(module), f"validate_{kind.replace('-', '_')}", None)
    if check is not None:
        check(params, where, task)


def run_chunk(request: ChunkRequest) -> ArmResult:
    """Run one chunk of an arm."""
    return runner(request.kind)(request)


# ---------------------------------------------------------------------- the neoRL arm
def _neorl_config(params: dict[str, Any], where: str) -> Any:
    from neorl_torch.config import AgentConfig, ConfigError, from_dict

    allowed = {"agent", "batch_seconds", "desire_after_minutes", "modality", "encoder", "pairs",
               "calibration_steps", "anticipation"}
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise ConfigError(f"unknown key {where}.{unknown[0]}; allowed: {sorted(allowed)}")
    agent = from_dict(AgentConfig, params.get("agent") or {}, f"{where}.agent")
    agent.validate(f"{where}.agent")
    return agent


#: neoRL arm keys that only the water maze reads (its PC or latent navigation space).
MAZE_ONLY_KEYS = ("modality", "encoder", "pairs", "calibration_steps", "anticipation")


def validate_neorl(params: dict[str, Any], where: str, task: str = "waterworld") -> Any:
    """Check a neoRL arm's parameters for its task; return its AgentConfig.

    They are ``agent`` (AgentConfig fields), ``batch_seconds`` and ``desire_after_minutes``
    (latent learning: desire nothing until then); on task ``watermaze`` also ``modality``
    (``pc`` or ``latent``), ``encoder``, ``pairs``, ``calibration_steps`` and ``anticipation``.
    On WaterWorld those maze keys are refused rather than ignored.
    """
    from neorl_torch.agent import ANTICIPATIONS
    from neorl_torch.config import ConfigError

    agent = _neorl_config(params, where)
    check_task(task, TASKS, "kind 'neorl'", where)
    if task == "waterworld":
        maze_keys = [key for key in MAZE_ONLY_KEYS if key in params]
        if maze_keys:
            raise ConfigError(
                f"{where}.{maze_keys[0]} is read on task 'watermaze' only (the water maze's "
                f"navigation space), got it on task='waterworld'; WaterWorld arms choose "
                f"modalities with {where}.agent.modalities"
            )
    elif "modalities" in (params.get("agent") or {}):
        raise ConfigError(
            f"{where}.agent.modalities is not read on task 'watermaze'; the maze's navigation "
            f"space is {where}.modality ('pc' or 'latent')"
        )
    modality = params.get("modality", "pc")
    if modality not in ("pc", "latent"):
        raise ConfigError(
            f"{where}.modality must be 'pc' or 'latent' (water maze), got {modality!r}"
        )
    pairs = params.get("pairs", [[0, 1]])
    if not isinstance(pairs, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(d, int) and d >= 0 for d in p)
        for p in pairs
    ):
        raise ConfigError(
            f"{where}.pairs must be a list of [i, j] latent dimensions, got {pairs!r}"
        )
    steps = params.get("calibration_steps", 2000)
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ConfigError(f"{where}.calibration_steps must be an integer >= 1, got {steps!r}")
    anticipation = params.get("anticipation", "raw")
    if anticipation not in ANTICIPATIONS:
        raise ConfigError(
            f"{where}.anticipation must be one of {list(ANTICIPATIONS)}, got {anticipation!r}"
        )
    after = params.get("desire_after_minutes")
    if after is not None and not (
        isinstance(after, (int, float)) and not isinstance(after, bool) and after >= 0
    ):
        raise ConfigError(f"{where}.desire_after_minutes must be a number >= 0, got {after!r}")
    return agent


def run_neorl(request: ChunkRequest) -> ArmResult:
    """Run a chunk of neoRL agents with :class:`~neorl_torch.training.NeoRLTrainer`."""
    import dataclasses

    from neorl_torch.config import TrainConfig
    from neorl_torch.training import NeoRLTrainer

    params = request.params
    agent = validate_neorl(params, request.arm, request.task)
    maze = request.task == "watermaze"
    config = TrainConfig(
        name=request.arm.replace("/", "-") or "neorl",
        runs=len(request.run_ids),
        minutes=request.minutes,
        seed=request.seed,
        batch_seconds=params.get("batch_seconds", 0.2),
        env={} if maze else dataclasses.asdict(request.world),
        agent=agent,
        threads=request.threads,
        value_map_every_minutes=0.0 if maze else 1.0,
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

    env = agents = on_batch = None
    if maze:
        env, agents = _maze_parts(request, agent, config.seed)
        on_batch = _record_escapes
    trainer = NeoRLTrainer(
        config,
        request.work_dir,
        run_ids=request.run_ids,
        tensorboard=request.tb_dir is not None,
        progress=False,
        on_phase=on_phase,
        tb_dir=request.tb_dir,
        env=env,
        agent=agents,
        on_batch=on_batch,
    )
    result = trainer.train()
    if request.progress is not None:
        request.progress(request.minutes)
    metrics = {}
    if maze:
        metrics["escape_latency_s"] = late_escape_latency(
            trainer.extra_state, len(request.run_ids), request.minutes * 60
        )
    return ArmResult(
        rewards=result.rewards,
        agent_steps_per_second=result.agent_steps_per_second,
        wall_seconds=result.wall_seconds,
        green=result.green,
        red=result.red,
        metrics=metrics,
    )


# ---------------------------------------------------------------------- the water maze
#: Where studies keep the encoder they train for the water maze (written, never downloaded).
DEFAULT_ENCODER = "artifacts/watermaze_encoder.pt"


def ensure_encoder(path: str | Path, maze: Any) -> Path:
    """The encoder file at ``path``, trained first (seeded, self-supervised) if it is missing.

    A lock file makes concurrent workers wait for one training instead of each training.
    """
    import fcntl

    from neorl_torch.encoders import EncoderConfig, train_encoder

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.exists():
            train_encoder(EncoderConfig(maze=maze), path)
    return path


def _maze_parts(request: ChunkRequest, agent_config: Any, seed: int) -> tuple[Any, Any]:
    """The water mazes and the neoRL agents (PC or latent, anticipated-reward desire)."""
    import torch

    from neorl_torch.agent import NeoRLAgent
    from neorl_torch.encoders import load_encoder
    from neorl_torch.envs.watermaze import PIXELS, WaterMazeTorchEnv
    from neorl_torch.nres.latent import latent_modalities
    from neorl_torch.nres.modalities import PlaceCells

    params, maze = request.params, request.world
    env = WaterMazeTorchEnv(len(request.run_ids), maze, seed=seed, world_ids=request.run_ids)
    if params.get("modality", "pc") == "pc":
        modalities = [
            PlaceCells(maze.world_size, agent_config.resolutions, desire_source="anticipated")
        ]
    else:
        encoder, _ = load_encoder(ensure_encoder(params.get("encoder", DEFAULT_ENCODER), maze))
        modalities = latent_modalities(
            encoder, params.get("pairs", [[0, 1]]), observation_key=PIXELS,
            resolutions=agent_config.resolutions, desire_source="anticipated",
        )
        # Calibrate the tiles on frames of random exploration in mazes of their own seed.
        calibration = WaterMazeTorchEnv(8, maze, seed=12345)
        frames = calibration.rollout(
            params.get("calibration_steps", 2000), break_when_any_done=False
        ).get(PIXELS)
        frames = frames.reshape(-1, *frames.shape[2:])
        for m in modalities:
            m.calibrate(frames)
        torch.set_num_threads(request.threads)
    agents = NeoRLAgent(
        modalities, num_runs=len(request.run_ids), coupling=agent_config.coupling,
        alpha=agent_config.alpha, gamma=agent_config.gamma, epsilon=agent_config.epsilon,
        desire=(1.0, 0.0), seed=seed, run_ids=request.run_ids, backend=agent_config.backend,
        anticipation=params.get("anticipation", "raw"),
    )
    return env, agents


def record_escapes(
    records: list[list[tuple[float, float]]], reached: np.ndarray, trial_steps: np.ndarray,
    start_step: int, dt: float,
) -> None:
    """Append (game second, escape latency in s) of every platform reach of a batch [R, T].

    Args:
        records: one list per run, appended to.
        reached (array, [R, T]): the platform was reached, per run and step of the batch.
        trial_steps (int array, [R, T]): the env's ``trial_steps`` (the trial's length on a reach).
        start_step (int): game steps done before the batch.
        dt (float): game seconds per step.
    """
    for r, t in zip(*np.nonzero(reached), strict=True):
        records[int(r)].append(((start_step + int(t) + 1) * dt, float(trial_steps[r, t]) * dt))


def _record_escapes(trainer: Any, batch: Any) -> None:
    """Keep (game second, escape latency in s) of every platform reach, per run."""
    from neorl_torch.envs.watermaze import REACHED, TRIAL_STEPS

    nxt = batch.get("next")
    reached = nxt.get(REACHED).numpy()
    records = trainer.extra_state.setdefault("escapes", [[] for _ in range(reached.shape[0])])
    # trainer.step: steps done before this batch (the trainer advances it afterwards).
    record_escapes(records, reached, nxt.get(TRIAL_STEPS).numpy(), trainer.step,
                   1.0 / trainer.steps_per_second)


def late_escape_latency(extra: dict, runs: int, total_seconds: float) -> np.ndarray:
    """Per run: mean escape latency (s) of the trials ending in the last 10 % of game time."""
    escapes = extra.get("escapes", [[] for _ in range(runs)])
    out = np.full(runs, np.nan)
    for r, trials in enumerate(escapes):
        late = [latency for when, latency in trials if when >= 0.9 * total_seconds]
        if late:
            out[r] = float(np.mean(late))
    return out
