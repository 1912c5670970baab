"""The neoRL arm of a study: agents trained by :class:`~neorl_torch.train.trainer.NeoRLTrainer`.

On WaterWorld the arm trains the agent its ``agent`` section describes. On the water maze
(``task: watermaze``) it navigates by place cells or by the latent space of the maze's autoencoder
(:mod:`neorl_torch.envs.maze_encoder`: the one shipped in the package by default, or a file of
the arm's own, trained once under a lock where it is missing), desires the
anticipated reward, and reports the escape latency of the late trials.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from neorl_torch.train.chunks import ArmResult, ChunkRequest

# The params' check lives beside the saved agents, which read the same params back.
from neorl_torch.train.neorl_params import (  # noqa: F401
    DEFAULT_ENCODER,
    MAZE_ONLY_KEYS,
    VALUE_MAPS_PER_RUN,
    NeoRLArmParams,
    validate_neorl,
)


def run_neorl(request: ChunkRequest) -> ArmResult:
    """Run a chunk of neoRL agents with :class:`~neorl_torch.train.trainer.NeoRLTrainer`."""
    import dataclasses

    from neorl_torch.train.config import TrainConfig
    from neorl_torch.train.trainer import NeoRLTrainer

    arm = validate_neorl(request.params, request.arm, request.task)
    if request.device is not None:
        arm.agent = dataclasses.replace(arm.agent, device=request.device)
    agent = arm.agent
    maze = request.task == "watermaze"
    config = TrainConfig(
        name=request.arm.replace("/", "-") or "neorl",
        runs=len(request.run_ids),
        minutes=request.minutes,
        seed=request.seed,
        batch_seconds=arm.batch_seconds,
        env={} if maze else dataclasses.asdict(request.world),
        agent=agent,
        threads=request.threads,
        # Five value maps per run, evenly over its game time (the last at its end): a study's
        # chunk keeps them in memory until its driver writes them (docs/tensorboard.md).
        value_map_every_minutes=request.minutes / VALUE_MAPS_PER_RUN,
        logger=request.logger,
    )
    desire = list(agent.desire)
    after = arm.desire_after_minutes
    steps_per_minute = 60 * request.world.steps_per_second
    on_phase = None
    if after is not None:
        def on_phase(trainer: NeoRLTrainer, step: int) -> None:
            # Latent learning: no desire (no purposive behaviour) until the phase ends.
            trainer.agent.set_desire([0.0, 0.0] if step < after * steps_per_minute else desire)
    elif arm.desire_schedule is not None:
        on_phase = _scheduled_desire(arm.desire_schedule, desire, steps_per_minute)

    env = agents = None
    if maze:
        env, agents = _maze_parts(request, arm, config.seed)
    trainer = NeoRLTrainer(
        config,
        request.work_dir,
        run_ids=request.run_ids,
        tensorboard=request.tb_dir is not None and not request.keep_logs,
        progress=False,
        on_phase=on_phase,
        tb_dir=request.tb_dir,
        env=env,
        agent=agents,
        on_progress=request.progress,
        # A damaged chunk checkpoint is set aside and its runs redone, or every rerun of the
        # study would fail on it the same way.
        discard_damaged_checkpoint=True,
        keep_logs=request.keep_logs,
    )
    result = trainer.train()
    saved = None
    if request.save_agents:
        from neorl_torch.train.neorl_saved import neorl_payloads, saved_config

        saved = neorl_payloads(
            trainer.agent,
            saved_config(request.arm, request.task, request.params, request.world,
                         request.seed, request.minutes, trainer.agent),
            request.run_ids, trainer.step,
        )
    memory = trainer.recorder.memory
    if request.progress is not None:
        request.progress(request.minutes)
    return ArmResult(
        rewards=result.rewards,
        agent_steps_per_second=result.agent_steps_per_second,
        wall_seconds=result.wall_seconds,
        green=result.green,
        red=result.red,
        metrics=trainer.recorder.metrics(),
        agents=saved,
        logs=None if memory is None else memory.records,
        trials=trainer.recorder.trials(),
    )


def _scheduled_desire(schedule: list[dict[str, Any]], default: list[float],
                      steps_per_minute: float) -> Any:
    """An ``on_phase`` that sets the schedule's desire before each batch and logs each switch.

    A switch (and the desire at step 0) is logged as the scalars ``desire/green`` and
    ``desire/red`` at its step, so TensorBoard marks where behaviour should change.
    """
    from neorl_torch.train.neorl_params import desire_at

    current: list[list[float]] = []

    def on_phase(trainer: Any, step: int) -> None:
        wanted = desire_at(schedule, default, step / steps_per_minute)
        if current and current[0] == wanted:
            return
        trainer.agent.set_desire(wanted)
        current[:] = [wanted]
        logger = trainer.recorder.logger
        if logger is not None:
            logger.scalars({"desire/green": wanted[0], "desire/red": wanted[1]}, step)

    return on_phase


# ---------------------------------------------------------------------- the water maze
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


def encoder_file(encoder: str, maze: Any, where: str) -> Path:
    """The file a latent arm's ``encoder`` names: the shipped one, or a path (trained if missing).

    Raises:
        ConfigError: ``encoder`` is "shipped" and ``maze`` draws other frames than the default
            maze the shipped encoder was trained on (naming the field).
    """
    from neorl_torch.config import ConfigError
    from neorl_torch.envs.shipped_encoder import (
        SHIPPED,
        frame_mismatch,
        shipped_config,
        shipped_encoder_file,
    )

    if encoder != SHIPPED:
        return ensure_encoder(encoder, maze)
    mismatch = frame_mismatch(shipped_config().maze, maze)
    if mismatch is not None:
        raise ConfigError(
            f"{where}.encoder is 'shipped', an encoder of the default maze's frames, but this "
            f"maze has {mismatch}; give {where}.encoder a file path to train one for this maze"
        )
    return shipped_encoder_file()


#: The latent tiles are calibrated on random exploration of these many mazes (ids 0..7), seeded
#: with CALIBRATION_SEED for the mazes and the actions alike, whatever the arm's seed.
CALIBRATION_MAZES = 8
CALIBRATION_SEED = 12345


def _maze_parts(request: ChunkRequest, arm: NeoRLArmParams, seed: int) -> tuple[Any, Any]:
    """The water mazes and the neoRL agents (PC or latent, anticipated-reward desire)."""
    import torch

    from neorl_torch.agent.config import build_agent, self_motion
    from neorl_torch.envs.maze_encoder import collect_frames, load_encoder
    from neorl_torch.envs.watermaze import PIXELS, WaterMazeTorchEnv
    from neorl_torch.nres.latent import latent_modalities
    from neorl_torch.nres.modalities import PlaceCells

    maze, agent_config = request.world, arm.agent
    env = WaterMazeTorchEnv(len(request.run_ids), maze, seed=seed, world_ids=request.run_ids)
    if arm.modality == "pc":
        modalities = [
            PlaceCells(maze.world_size, agent_config.resolutions, desire_source="anticipated",
                       **self_motion(agent_config))
        ]
    else:
        encoder, _ = load_encoder(encoder_file(arm.encoder, maze, request.arm))
        modalities = latent_modalities(
            encoder, arm.pairs, observation_key=PIXELS,
            resolutions=agent_config.resolutions, desire_source="anticipated",
            **self_motion(agent_config),
        )
        # Calibrate the tiles on frames of random exploration in mazes of their own seed, with
        # actions of their own seed too: torchrl's random actions (a rollout without a policy)
        # draw from torch's global generator, whose state in a study worker depends on the
        # chunks that ran there before, and the tile bounds (so every run after desire switches
        # on) came out different from one study to the next.
        frames, _ = collect_frames(
            maze, CALIBRATION_MAZES, arm.calibration_steps, 1, seed=CALIBRATION_SEED
        )
        frames = torch.from_numpy(frames)
        for m in modalities:
            m.calibrate(frames)
    agents = build_agent(agent_config, request.run_ids, seed, modalities=modalities)
    return env, agents
