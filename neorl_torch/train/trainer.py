"""Training neoRL agents: R independent runs in one batched WaterWorld, fed by a torchrl Collector.

Data flow per collector batch (``batch_seconds`` of game time, 0.2 s by default): the collector
steps the batched env with the agent as its policy and yields a TensorDict ``[R, T]``; the OVFs
learn from it at once, in time order; the :class:`~neorl_torch.train.recorder.Recorder` (the
baselines' too) bins the rewards per run, counts catches and gives TensorBoard the proficiency,
catch rates, TD error and speed. Checkpoints hold the agents, the worlds (bodies and
random streams) and the bins so far, written atomically; a resumed run continues exactly where the
interrupted one was and gives the same results.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from neorl_torch import keys
from neorl_torch.agent.config import build_agent
from neorl_torch.agent.policy import NeoRLAgent
from neorl_torch.compiled import from_alias, note_fallback, resolve
from neorl_torch.config import CheckpointError, shown, to_dict
from neorl_torch.envs.base import BatchedTaskEnv
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.envs.watermaze import TRIAL_STEPS
from neorl_torch.threads import use_threads
from neorl_torch.train.checkpoint import (
    CHECKPOINT,
    CHECKPOINT_VERSION,
    PickledCheckpointError,
    check_like,
    checksum_path,
    read_checkpoint_file,
    write_checkpoint_file,
)
from neorl_torch.train.clock import steps_per_batch, total_steps
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.lean import LeanLoop, lean_unsupported_reason
from neorl_torch.train.recorder import Recorder, batch_outcome

#: Runs (by id) whose value maps a trainer logs: the first few of any study arm.
VALUE_MAP_RUNS = 3


def _check_world_size(agent: NeoRLAgent, env: Any) -> None:
    """Place and object-vector cells must be sized for the env's world (their tiles clamp)."""
    from neorl_torch.nres.modalities import ObjectVectorCells, PlaceCells

    world = getattr(getattr(env, "config", None), "world_size", None)
    if world is None:
        return
    for m in agent.modalities:
        if isinstance(m, (PlaceCells, ObjectVectorCells)):
            size = float(m.navigation_map.hi.max())
            if not math.isclose(size, world):
                raise ValueError(
                    f"modality {m.name!r} is sized for a world of {size:g} px, the env's world "
                    f"is {world:g} px: build it with world_size={world:g}"
                )


@dataclass
class TrainResult:
    """What a training produced.

    Attributes:
        rewards (ndarray, [R, nbins]): reward per run summed in each 0.2 s bin of game time.
        green, red (ndarray, [R, nbatches]): catches per run and collector batch.
        agent_steps_per_second (float): R x steps / wall seconds of collection and learning.
        wall_seconds (float): wall time of this call (after a resume: of this part only).
        resumed_from_step (int): game steps done before this call (0 for a fresh start).
    """

    rewards: np.ndarray
    green: np.ndarray
    red: np.ndarray
    agent_steps_per_second: float
    wall_seconds: float
    resumed_from_step: int


class NeoRLTrainer:
    """Train R neoRL runs of one config, with TensorBoard logs and resumable checkpoints.

    Args:
        config (TrainConfig): the setup (validated).
        out_dir (Path): folder for the checkpoint and ``tb/`` logs; None writes nothing.
        run_ids (sequence of int, optional): which runs of the setup to train (default
            ``0..runs-1``); run r draws from (seed, r) whatever else shares the batch.
        tensorboard (bool): write logs (with ``config.logger``, to ``tb_dir``, default
            ``out_dir/tb``; ``csv_logs/`` or ``wandb/`` for those loggers).
        tb_dir (Path, optional): log folder, when not the default.
        progress (bool): show a progress bar in game minutes.
        on_phase (callable, optional): ``on_phase(trainer, step)`` is called before every
            batch, e.g. to switch desire on after a latent-learning phase.
        env (BatchedTaskEnv, optional): another batched task instead of the config's WaterWorld
            (for example the water maze), with ``batch_size [R]``.
        agent (NeoRLAgent, optional): prebuilt agents (e.g. on a latent modality) instead of the
            config's.
        on_batch (callable, optional): ``on_batch(trainer, batch)`` after each batch is learned,
            for task metrics; it may keep its data in ``trainer.extra_state`` (a dict of plain
            values), which checkpoints save and restore.
        implementation (str, optional): ``"compiled"`` (the default): where the setup allows
            (:func:`~neorl_torch.train.lean.lean_unsupported_reason`, no ``on_batch``), drive
            the env's engine directly instead of through a Collector: the same data to the bit,
            several times faster (:mod:`neorl_torch.train.lean`); where it does not, the
            Collector loop runs and a warning says why, once. ``"reference"``: the Collector
            loop, and the env and agents the trainer builds run their reference code too. None:
            ``config.implementation``, else the process default (:mod:`neorl_torch.compiled`).
        lean (bool, optional): deprecated: False runs the Collector loop (the env and agents
            as ``implementation`` says).
        on_progress (callable, optional): ``on_progress(minutes_done)`` about every 0.05 game
            minutes (a study's progress report).
        discard_damaged_checkpoint (bool): a checkpoint that cannot be read back (cut short,
            overwritten, not a checkpoint) is set aside as ``checkpoint.pt.damaged`` and the
            runs start over, with a warning naming it (what a study's chunks do); False raises
            :class:`CheckpointError` naming it.
        keep_logs (bool): log into memory instead (``trainer.recorder.memory.records``), for a
            driver that writes the logs elsewhere.

    Bins, catches, task metrics (the water maze's escape latencies) and TensorBoard scalars are
    the :class:`~neorl_torch.train.recorder.Recorder`'s, as for every baseline.
    """

    def __init__(
        self,
        config: TrainConfig,
        out_dir: str | Path | None = None,
        run_ids: Sequence[int] | None = None,
        tensorboard: bool = True,
        progress: bool = True,
        on_phase: Callable[[NeoRLTrainer, int], None] | None = None,
        tb_dir: str | Path | None = None,
        env: BatchedTaskEnv | None = None,
        agent: NeoRLAgent | None = None,
        on_batch: Callable[[NeoRLTrainer, TensorDictBase], None] | None = None,
        lean: bool | None = None,
        on_progress: Callable[[float], None] | None = None,
        discard_damaged_checkpoint: bool = False,
        keep_logs: bool = False,
        implementation: str | None = None,
    ) -> None:
        if not isinstance(config, TrainConfig):
            raise ValueError(
                f"config must be a TrainConfig (load_train_config(path) reads one from YAML), "
                f"got config={config!r} of type {type(config).__name__}"
            )
        config.validate()
        self.discard_damaged_checkpoint = discard_damaged_checkpoint
        loop = from_alias(None, "lean", lean, {True: "compiled", False: "reference"})
        self.implementation = resolve(
            implementation if implementation is not None else config.implementation)
        self.lean = loop != "reference" and self.implementation == "compiled"
        self.config = config
        self.world = config.world_config()
        self.run_ids = list(range(config.runs)) if run_ids is None else list(run_ids)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.keep_logs = keep_logs
        if tb_dir is None and self.out_dir is not None:
            from neorl_torch.train.logs import LOG_FOLDERS

            tb_dir = self.out_dir / LOG_FOLDERS[config.logger]
        self.tb_dir = Path(tb_dir) if tensorboard and tb_dir is not None else None
        self.progress = progress
        self.on_phase = on_phase
        self.on_batch = on_batch
        self.extra_state: dict[str, Any] = {}
        use_threads(config.threads)
        R = len(self.run_ids)
        if env is None:
            env = WaterWorldTorchEnv(R, self.world, seed=config.seed, world_ids=self.run_ids,
                                     implementation=self.implementation)
        if env.batch_size != torch.Size([R]):
            raise ValueError(f"env must hold R={R} worlds, got batch_size {tuple(env.batch_size)}")
        self.env = env
        self.agent = agent or build_agent(config.agent, self.run_ids, config.seed, self.world,
                                          implementation=self.implementation)
        if self.agent.num_runs != R:
            raise ValueError(f"agent must hold R={R} runs, got {self.agent.num_runs}")
        _check_world_size(self.agent, env)
        self.steps_per_second = env.config.steps_per_second
        self.steps_per_batch = steps_per_batch(config.batch_seconds, self.steps_per_second)
        self.total_steps = total_steps(config.minutes, self.steps_per_second, self.steps_per_batch)
        self.step = 0
        self.recorder = Recorder(
            R, self.steps_per_second, config.minutes, env.task, progress=on_progress,
            log_every=max(1, round(config.log_every_seconds * self.steps_per_second
                                   / self.steps_per_batch)),
        )

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_path(self) -> Path | None:
        """Where the checkpoint lives (None without out_dir)."""
        return None if self.out_dir is None else self.out_dir / CHECKPOINT

    def _checkpoint_state(self) -> dict[str, Any]:
        recorded = self.recorder.state_dict()
        extra = dict(self.extra_state)
        if recorded["escapes"] is not None:
            extra["escapes"] = recorded["escapes"]
        if self.recorder.memory is not None:
            # In-memory logs (a study's chunk) resume with the chunk: its driver writes them
            # once, whole (plain numbers and text; images are not kept).
            extra["log_scalars"] = [list(r) for r in self.recorder.memory.records
                                    if r[0] == "scalars"]
        return {
            "version": CHECKPOINT_VERSION,
            "config": to_dict(self.config),
            "run_ids": self.run_ids,
            "step": self.step,
            "agent": self.agent.state_dict(),
            "world": self.env.world_state(),
            "binner": recorded["binner"],
            "extra": extra,
            "green": recorded["green"],
            "red": recorded["red"],
        }

    def save_checkpoint(self) -> None:
        """Write the checkpoint atomically (a temp file, then a rename), with a checksum."""
        path = self.checkpoint_path
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        write_checkpoint_file(path, self._checkpoint_state())

    def _load_checkpoint(self) -> dict[str, Any] | None:
        path = self.checkpoint_path
        if path is None or not path.exists():
            return None
        try:
            state = read_checkpoint_file(path)
        except PickledCheckpointError:
            raise  # never set aside unread as merely damaged: the user is told what it is
        except CheckpointError as error:
            if not self.discard_damaged_checkpoint:
                raise
            aside = path.with_name(path.name + ".damaged")
            os.replace(path, aside)
            checksum_path(path).unlink(missing_ok=True)
            print(f"neorl-torch: {error}; set aside as {aside}, its runs start over",
                  file=sys.stderr)
            return None
        config, run_ids = state.get("config"), state.get("run_ids")
        if not isinstance(config, dict) or not isinstance(run_ids, list) \
                or not all(type(r) is int for r in run_ids) \
                or _results_config(config) != _results_config(to_dict(self.config)) \
                or run_ids != self.run_ids:
            raise CheckpointError(
                f"checkpoint {path} was written for another config or other runs; remove it or "
                f"use another output folder"
            )
        self._check_checkpoint(path, state)
        return state

    def _check_checkpoint(self, path: Path, state: dict[str, Any]) -> None:
        """Hold a loaded checkpoint to what this trainer builds, before any of it is used."""
        template = self._checkpoint_state()
        check_like(path, "its state", sorted(state), sorted(template))
        step = state["step"]
        if isinstance(step, bool) or not isinstance(step, int) or not (
                0 <= step <= self.total_steps and step % self.steps_per_batch == 0):
            raise CheckpointError(
                f"checkpoint {path} does not fit this setup: step {shown(step)} is not a "
                f"whole number of batches of {self.steps_per_batch} in [0, {self.total_steps}]"
            )
        agent = dict(template["agent"])
        extra = agent.pop("_extra_state", None)
        # A sparse OVF pool's length is the rows its runs stored; the layer checks its rows.
        pooled = {k: agent.pop(k) for k in self.agent.pooled_state_keys()}
        check_like(path, "agent", sorted(state["agent"]), sorted(template["agent"]))
        check_like(path, "agent", {k: state["agent"][k] for k in agent}, agent)
        check_like(path, "agent", {k: state["agent"][k] for k in pooled}, pooled,
                   free_shape=True)
        if extra is not None:
            check_like(path, "agent._extra_state", state["agent"]["_extra_state"], extra,
                       free_shape=True)
        check_like(path, "world", state["world"], template["world"])
        R, batches = len(self.run_ids), step // self.steps_per_batch
        binner = self.recorder.binner
        bins = template["binner"]
        check_like(path, "binner", state["binner"], bins, free_shape=True)
        got = state["binner"]
        nbins, pending = got["bins"].shape[-1] if got["bins"].ndim == 2 else -1, got["pending"]
        if got["bins"].ndim != 2 or got["bins"].shape[0] != R or got["partial"].shape != (R,) \
                or nbins * binner.steps_per_bin + pending != step:
            raise CheckpointError(
                f"checkpoint {path} does not fit this setup: its reward bins "
                f"{list(got['bins'].shape)} (+ {str(pending)[:20]} steps) do not make "
                f"step {step} of R={R} runs"
            )
        for name in ("green", "red"):
            value = state[name]
            if step == 0 and value is None:
                continue
            want = np.zeros((R, batches), dtype=np.int64)
            check_like(path, name, value, want)
        if not isinstance(state["extra"], dict):
            raise CheckpointError(f"checkpoint {path} does not fit this setup: extra is "
                                  f"{type(state['extra']).__name__}, expected a dict")

    # ------------------------------------------------------------------ the loop
    def train(self, resume: bool = True) -> TrainResult:
        """Run (or finish) the training; returns the per-run reward bins."""
        state = self._load_checkpoint() if resume else None
        if state is not None:
            # The collector's first reset hands out the restored worlds.
            with _refused_as(self.checkpoint_path, "world"):
                self.env.load_world_state(state["world"])
        R, T = len(self.run_ids), self.steps_per_batch
        reason = "an on_batch callback reads every batch's TensorDict" \
            if self.on_batch is not None else lean_unsupported_reason(self.env, self.agent)
        if self.lean and reason is None:
            source: Any = LeanLoop(self.env, self.agent, T)
        else:
            if self.lean:
                note_fallback("NeoRLTrainer (the Collector loop, not the lean loop)", reason)
            source = _CollectorLoop(self.env, self.agent, T, self.on_batch, self)
        # The collector ran the policy once to learn its outputs: restore the agent after that,
        # so a resumed run draws exactly what the uninterrupted one would have.
        start_step = 0
        if state is not None:
            with _refused_as(self.checkpoint_path, "agent"):
                self.agent.load_state_dict(state["agent"])
            start_step = self.step = state["step"]
            self.extra_state = dict(state.get("extra", {}))
            escapes = self.extra_state.pop("escapes", None)
            log_scalars = self.extra_state.pop("log_scalars", None) or []
            with _refused_as(self.checkpoint_path, "recorded results"):
                self.recorder.load_state_dict({
                    "step": start_step, "batches": start_step // T, "binner": state["binner"],
                    "green": state["green"], "red": state["red"], "escapes": escapes,
                })
        recorder = self.recorder
        if self.keep_logs:
            recorder.keep_log(None if start_step else to_dict(self.config))
            if state is not None:
                recorder.memory.records[:0] = [
                    ("scalars", {str(k): float(v) for k, v in metrics.items()}, int(step))
                    for _, metrics, step in log_scalars if int(step) <= start_step
                ]
        elif self.tb_dir is not None:
            recorder.open_log(self.tb_dir, to_dict(self.config), purge_step=start_step,
                              logger=self.config.logger)
        bar = _progress(self.config.minutes, start_step / 60 / self.steps_per_second,
                        self.progress, self.config.name)
        t_start = time.perf_counter()
        t_checkpoint = t_start
        recorder.start()
        map_every = self.config.value_map_every_minutes * 60 * self.steps_per_second
        next_map = (self.step // map_every + 1) * map_every if map_every > 0 else None
        names = [m.name for m in self.agent.modalities]
        try:
            while self.step < self.total_steps:
                if self.on_phase is not None:
                    self.on_phase(self, self.step)
                learned, reward, green, red = source.next_batch()
                losses = None
                if recorder.logger is not None:
                    losses = {f"losses/abs_td_error/{name}": error.nanmean().item()
                              for name, error in zip(names, learned.abs_td_error.values(),
                                                     strict=True)}
                trial_steps = source.trial_steps() if recorder.escapes is not None else None
                recorder.record_outcome(reward, green, red, trial_steps, losses)
                self.step += T
                bar.update(T / 60 / self.steps_per_second)
                # (within a millionth of a step: five maps of 1.3 / 5 game minutes add up to
                # 3,900.0000000000005 steps, and the last map of the run was lost to rounding)
                if recorder.logger is not None and next_map is not None \
                        and self.step >= next_map - 1e-6:
                    self._log_value_map(recorder.logger, source.last_state())
                    next_map += map_every
                if time.perf_counter() - t_checkpoint >= self.config.checkpoint_every_seconds:
                    self.save_checkpoint()
                    t_checkpoint = time.perf_counter()
        finally:
            source.close()
            bar.close()
            recorder.close()
        wall = time.perf_counter() - t_start
        self.save_checkpoint()
        done = self.step - start_step
        return TrainResult(
            rewards=recorder.binner.bins,
            green=recorder.green,
            red=recorder.red,
            agent_steps_per_second=R * done / wall if wall > 0 else float("nan"),
            wall_seconds=wall,
            resumed_from_step=start_step,
        )

    def _log_value_map(self, logger: Any, state: TensorDictBase) -> None:
        """Log ``value_map/run<r>`` for each run r < :data:`VALUE_MAP_RUNS` of this chunk.

        Which runs get maps depends on the run ids alone, not on how a study chunked them.
        """
        from neorl_torch.train.draw import value_map_image
        from neorl_torch.train.value_map import value_map

        for index, run in enumerate(self.run_ids):
            if run >= VALUE_MAP_RUNS:
                continue
            values = value_map(self.agent, state, self.world.world_size, run=index,
                               observe=getattr(self.env, "observe_at", None))
            if keys.CREEP_POSITION in state.keys():
                elements = state.get(keys.CREEP_POSITION)[index].numpy()
                kinds = state.get(keys.CREEP_KIND)[index].numpy()
            else:  # the water maze: its platform, drawn as a green element
                elements = state.get(keys.PLATFORM_POSITION)[index].numpy().reshape(1, 2)
                kinds = np.zeros(1, dtype=np.int64)
            image = value_map_image(
                values.numpy(), elements, kinds, state.get(keys.AGENT_POSITION)[index].numpy(),
                self.world.world_size,
            )
            logger.image(f"value_map/run{run}", image, self.step)


@contextlib.contextmanager
def _refused_as(path: Path | None, part: str) -> Iterator[None]:
    """Turn what restoring ``part`` of a checked checkpoint still refuses into CheckpointError."""
    try:
        yield
    except (ValueError, TypeError, KeyError, IndexError, RuntimeError) as error:
        cause = str(error).strip().splitlines()[0][:200] if str(error).strip() else ""
        raise CheckpointError(
            f"checkpoint {path} does not fit this setup: its {part} cannot be restored "
            f"({type(error).__name__}: {cause}); delete it, or rerun with --fresh"
        ) from None


def _results_config(config: Any) -> Any:
    """A config without what cannot change a run's results (logger, implementation, device)."""
    if not isinstance(config, dict):
        return config
    config = {k: v for k, v in config.items() if k not in ("logger", "implementation")}
    agent = config.get("agent", {})
    if isinstance(agent, dict):
        config["agent"] = {k: v for k, v in agent.items() if k != "device"}
    return config


class _CollectorLoop:
    """Batches from a torchrl Collector with the agent as its policy, learned as they come."""

    def __init__(self, env: Any, agent: NeoRLAgent, steps_per_batch: int,
                 on_batch: Callable[[NeoRLTrainer, TensorDictBase], None] | None,
                 trainer: NeoRLTrainer) -> None:
        from torchrl.collectors import Collector

        self.agent, self.on_batch, self.trainer = agent, on_batch, trainer
        self.collector = Collector(
            env,
            agent,
            frames_per_batch=env.batch_size[0] * steps_per_batch,
            total_frames=-1,
            auto_register_policy_transforms=False,
            track_traj_ids=False,
        )
        self._batches = iter(self.collector)
        self._batch: TensorDictBase | None = None

    def next_batch(self) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
        batch = self._batch = next(self._batches)
        learned = self.agent.learn(batch)
        if self.on_batch is not None:
            self.on_batch(self.trainer, batch)
        return (learned, *batch_outcome(batch.get(keys.NEXT)))

    def trial_steps(self) -> np.ndarray:
        """The water maze's ``trial_steps`` of the last batch, [R, T]."""
        return self._batch.get((keys.NEXT, TRIAL_STEPS)).numpy()

    def last_state(self) -> TensorDictBase:
        return self._batch[:, -1].get(keys.NEXT)

    def close(self) -> None:
        self.collector.shutdown()


def _progress(total_minutes: float, done_minutes: float, enabled: bool, name: str) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=round(total_minutes, 4),
        initial=round(done_minutes, 4),
        unit="game-min",
        desc=name,
        disable=not enabled,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} game-min "
        "[{elapsed}<{remaining}]",
    )

