"""The neoRL arm of a study: agents trained by :class:`~neorl_torch.train.trainer.NeoRLTrainer`.

On WaterWorld the arm trains the agent its ``agent`` section describes. On the water maze
(``task: watermaze``) it navigates by place cells or by the latent space of the maze's autoencoder
(:mod:`neorl_torch.envs.maze_encoder`, trained once per encoder file under a lock), desires the
anticipated reward, and reports the escape latency of the late trials.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from neorl_torch.train.chunks import TASKS, ArmResult, ChunkRequest, check_task


def _neorl_config(params: dict[str, Any], where: str) -> Any:
    from neorl_torch.agent.config import AgentConfig
    from neorl_torch.config import ConfigError, from_dict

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
    from neorl_torch.agent.policy import ANTICIPATIONS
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
    elif (params.get("agent") or {}).get("aversion_radius") is not None \
            or (params.get("agent") or {}).get("aversion_balance"):
        raise ConfigError(
            f"{where}.agent.aversion_radius and aversion_balance are read on task 'waterworld' "
            f"only (the water maze has no aversive elements), got one on task='watermaze'"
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
    """Run a chunk of neoRL agents with :class:`~neorl_torch.train.trainer.NeoRLTrainer`."""
    import dataclasses

    from neorl_torch.train.config import TrainConfig
    from neorl_torch.train.trainer import NeoRLTrainer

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
        from neorl_torch.envs.watermaze import late_escape_latency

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

    from neorl_torch.envs.maze_encoder import EncoderConfig, train_encoder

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

    from neorl_torch.agent.policy import NeoRLAgent
    from neorl_torch.envs.maze_encoder import load_encoder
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
        resolution_weights=agent_config.resolution_weights,
        replay_batches=agent_config.replay_batches,
    )
    return env, agents


def _record_escapes(trainer: Any, batch: Any) -> None:
    """Keep (game second, escape latency in s) of every platform reach, per run."""
    from neorl_torch.envs.watermaze import REACHED, TRIAL_STEPS, record_escapes

    nxt = batch.get("next")
    reached = nxt.get(REACHED).numpy()
    records = trainer.extra_state.setdefault("escapes", [[] for _ in range(reached.shape[0])])
    # trainer.step: steps done before this batch (the trainer advances it afterwards).
    record_escapes(records, reached, nxt.get(TRIAL_STEPS).numpy(), trainer.step,
                   1.0 / trainer.steps_per_second)
