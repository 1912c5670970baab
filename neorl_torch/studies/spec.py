"""A study's spec: its arms, runs, budget and task, read from YAML and checked before anything runs.

:func:`load_study` reads a study config; :func:`validate_study` checks every value (and each
arm's parameters, through the arm registry) and raises :class:`~neorl_torch.config.ConfigError`
naming the bad one; :func:`describe_changes` says what differs between two resolved configs.
"""

from __future__ import annotations

import dataclasses
import math
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.config import MAX_MINUTES, MAX_RUNS, ConfigError, read_yaml, shown
from neorl_torch.envs.tasks import TASKS, WorldConfig, world_config
from neorl_torch.studies.arms import ARM_KINDS, resolve_kind, validate_params
from neorl_torch.studies.grid import expand_arm
from neorl_torch.train.metrics import (
    BIN_SECONDS,
    steps_per_bin_for,
)


@dataclass
class ArmSpec:
    """One arm of a study."""

    name: str
    """label in tables and figures"""
    kind: str
    """learner kind: a built-in kind (neorl_torch.studies.arms.ARM_KINDS), a name registered
    under the entry-point group neorl_torch.arms, or an import path 'package.module:object'
    (docs/arms.md)"""
    params: dict[str, Any] = field(default_factory=dict)
    """the kind's parameters"""
    runs: int = 0
    """independent runs (0: the study's default)"""
    minutes: float = 0.0
    """game minutes per run (0: the study's default)"""
    grid_of: str = ""
    """the config arm whose ``grid`` this arm is one combination of ("" for a plain arm)"""
    grid_point: dict[str, Any] = field(default_factory=dict)
    """that combination: option (``agent.alpha``) -> value (see :mod:`neorl_torch.studies.grid`)"""

    @property
    def slug(self) -> str:
        """The arm's folder name."""
        return re.sub(r"[^A-Za-z0-9_.-]+", "-", self.name).strip("-") or "arm"


@dataclass
class StudySpec:
    """A comparison study: arms that run side by side on the same environment and budget."""

    name: str
    """study name, the config file's name when left out (default output folder
    results/<name>)"""
    arms: list[ArmSpec]
    """the arms"""
    runs: int = 20
    """independent runs per arm"""
    minutes: float = 15.0
    """game minutes per run"""
    seed: int = 0
    """study seed; run r of arm A draws from (seed, A, r)"""
    task: str = "waterworld"
    """the task every arm runs on: waterworld or watermaze (neorl_torch.envs.tasks)"""
    env: dict[str, Any] = field(default_factory=dict)
    """the task's world: fields of its config (WaterWorldConfig or WaterMazeConfig); empty for
    the defaults"""
    chunk_runs: int = 0
    """runs simulated together in one chunk (0: the runner sizes each arm's chunks from its kind's
    cost, for the shortest estimated wall time on the workers; see ``plan_chunk_runs``)"""
    description: str = ""
    """what the study shows"""
    save_agents: bool = False
    """save every learning run's agent at its end, under agents/<arm>/ (docs/agent-files.md)"""
    save_replay: bool = False
    """with save_agents: DQN agents keep their replay too (continued learning exactly where
    the run stopped; larger files, docs/agent-files.md)"""
    logger: str = "tensorboard"
    """torchrl logger of the study's logs: tensorboard, csv or wandb (offline); one log run per
    study run and one per arm (docs/tensorboard.md)"""
    log_window_seconds: float = 30.0
    """game seconds of the sliding window over which the logs' charts/proficiency (and
    green/red per s) are rates, one point per game second (docs/tensorboard.md); the run files
    keep the 0.2 s bins"""

    def world(self) -> WorldConfig:
        """The world of every arm: the task's config with the fields of ``env``."""
        return world_config(self.task, self.env)

    def arm_seed(self, arm: ArmSpec) -> int:
        """The arm's seed, derived from the study seed and the arm's name."""
        entropy = np.random.SeedSequence(self.seed, spawn_key=(zlib.crc32(arm.name.encode()),))
        return int(entropy.generate_state(1, np.uint32)[0])

    def resolved(self) -> dict[str, Any]:
        """The config with every default filled in: what ``study.json`` holds."""
        data = dataclasses.asdict(self)
        data["env"] = dataclasses.asdict(self.world())
        for arm in data["arms"]:
            arm["runs"] = arm["runs"] or self.runs
            arm["minutes"] = arm["minutes"] or self.minutes
            if not arm["grid_of"]:  # plain arms read as before grids existed
                del arm["grid_of"], arm["grid_point"]
        return data

    def arm_runs(self, arm: ArmSpec) -> int:
        """Runs of an arm."""
        return arm.runs or self.runs

    def arm_minutes(self, arm: ArmSpec) -> float:
        """Game minutes per run of an arm."""
        return arm.minutes or self.minutes


# ---------------------------------------------------------------------- config
def load_study(path: str | Path, overrides: dict[str, Any] | None = None) -> StudySpec:
    """Read and check a study config; unknown keys and bad values raise :class:`ConfigError`.

    Every error names the file.
    """
    data = read_yaml(path)
    data.setdefault("name", Path(path).stem)
    try:
        for key, value in (overrides or {}).items():
            if value is not None:
                data[key] = value
                arms = data.get("arms")
                for arm in arms if isinstance(arms, list) else []:
                    if isinstance(arm, dict):
                        arm.pop(key, None)
        return study_from_dict(data)
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None


def study_from_dict(data: Any, resolved: bool = False) -> StudySpec:
    """A checked :class:`StudySpec` from a config mapping, or a ``study.json`` (``resolved``).

    A ``study.json`` holds :meth:`StudySpec.resolved`: grids already expanded into arms.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"a study must be a mapping of keys, got a {type(data).__name__}")
    if "arms" not in data:
        raise ConfigError("a study needs an 'arms' list")
    allowed = {f.name for f in dataclasses.fields(StudySpec)}
    unknown = sorted(set(data) - allowed, key=str)
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]}; allowed keys: {sorted(allowed)}")
    data = dict(data)
    arms_data = data.pop("arms")
    if not isinstance(arms_data, list) or not arms_data:
        raise ConfigError(f"arms must be a non-empty list of arms, got {arms_data!r}")
    # A study.json holds the arms resolved (grids expanded, with grid_of and grid_point).
    arm_keys = ({f.name for f in dataclasses.fields(ArmSpec)} if resolved
                else {"name", "kind", "params", "runs", "minutes", "grid"})
    arms = []
    for i, arm in enumerate(arms_data):
        if not isinstance(arm, dict):
            raise ConfigError(f"arms[{i}] must be a mapping, got {arm!r}")
        bad = sorted(set(arm) - arm_keys, key=str)
        if bad:
            raise ConfigError(f"unknown key arms[{i}].{bad[0]}; allowed keys: {sorted(arm_keys)}")
        if "name" not in arm or "kind" not in arm:
            raise ConfigError(f"arms[{i}] needs a name and a kind")
        if resolved:
            arms.append(ArmSpec(**arm))
        else:
            task = data.get("task", "waterworld")
            arms += [ArmSpec(**a) for a in expand_arm(arm, f"arms[{i}]", task)]
    if "name" not in data:
        raise ConfigError("a study needs a name")
    study = StudySpec(arms=arms, **data)
    validate_study(study, load_kinds=not resolved)
    return study


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def validate_study(study: StudySpec, load_kinds: bool = True) -> None:
    """Check every value of a study; raise :class:`ConfigError` naming the bad one.

    Everything is checked before the first chunk starts: a value that would only fail when the
    summary is written (a description that is not text) fails here. ``load_kinds=False`` (a
    study folder's ``study.json``, checked when it was written) checks the params of the
    built-in kinds only and does not import an outside kind's module, so that ``neorl-torch
    plot`` reads a study from its files alone, where the learner's code is not installed.
    """
    if not isinstance(study.name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", study.name) \
            or study.name in (".", ".."):
        raise ConfigError(
            f"name must be letters, digits, '_', '.', '-' (not '.' or '..'), got {study.name!r}"
        )
    for key, value, low in (("runs", study.runs, 1), ("seed", study.seed, 0),
                            ("chunk_runs", study.chunk_runs, 0)):
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise ConfigError(f"{key} must be an integer >= {low}, got {key}={shown(value)}")
    if study.runs > MAX_RUNS:
        raise ConfigError(f"runs must be an integer in [1, {MAX_RUNS:,}], got runs={study.runs}")
    if not isinstance(study.save_agents, bool):
        raise ConfigError(f"save_agents must be true or false, got {study.save_agents!r}")
    if not isinstance(study.save_replay, bool):
        raise ConfigError(f"save_replay must be true or false, got {study.save_replay!r}")
    if study.save_replay and not study.save_agents:
        raise ConfigError(
            "save_replay: true keeps DQN replays in the saved agents and needs "
            "save_agents: true, got save_agents=false"
        )
    from neorl_torch.train.logs import check_logger

    check_logger(study.logger)
    if not (_is_number(study.log_window_seconds)
            and BIN_SECONDS <= study.log_window_seconds < math.inf):
        raise ConfigError(
            f"log_window_seconds must be a number of game seconds >= {BIN_SECONDS:g} (one bin), "
            f"finite, got log_window_seconds={study.log_window_seconds!r}"
        )
    if not (_is_number(study.minutes) and 0 < study.minutes <= MAX_MINUTES):
        raise ConfigError(f"minutes must be a number in (0, {MAX_MINUTES:g}] (game minutes a "
                          f"run), got minutes={shown(study.minutes)}")
    if not isinstance(study.description, str):
        raise ConfigError(
            f"description must be text (quote it in YAML), got description={study.description!r}"
        )
    if not isinstance(study.task, str) or study.task not in TASKS:
        raise ConfigError(f"task must be 'waterworld' or 'watermaze', got task={study.task!r}")
    if not isinstance(study.env, dict):
        raise ConfigError(f"env must be a mapping of the task's parameters, got {study.env!r}")
    try:
        world = study.world()
        steps_per_bin_for(BIN_SECONDS, world.dt)
    except ConfigError:
        raise
    except (TypeError, ValueError) as error:
        raise ConfigError(f"env: {error}") from None
    _check_whole_bins("minutes", study.minutes)
    for i, arm in enumerate(study.arms):
        if not isinstance(arm.name, str) or not arm.name.strip():
            raise ConfigError(
                f"arms[{i}].name must be non-empty text (quote a number in YAML), got "
                f"{arm.name!r}"
            )
        if arm.slug in (".", ".."):
            raise ConfigError(
                f"arms[{i}].name {arm.name!r} cannot name a folder (runs/{arm.slug} is not "
                f"inside the study); use letters or digits"
            )
    names = [arm.name for arm in study.arms]
    slugs = [arm.slug for arm in study.arms]
    if len(set(names)) != len(names) or len(set(slugs)) != len(slugs):
        raise ConfigError(f"arm names must be distinct (also as folder names), got {names}")
    for arm in study.arms:
        where = f"arm {arm.name!r}"
        # An outside kind's module is not imported to read a study's files (load_kinds=False).
        load = load_kinds or (isinstance(arm.kind, str) and arm.kind in ARM_KINDS)
        if load:
            resolve_kind(arm.kind, where)  # refused here, before any chunk, if it does not load
        elif not isinstance(arm.kind, str) or not arm.kind:
            raise ConfigError(f"{where}: kind must be a kind's name or an import path, got "
                              f"{arm.kind!r}")
        if not isinstance(arm.params, dict):
            raise ConfigError(f"{where}: params must be a mapping, got {arm.params!r}")
        if not isinstance(arm.runs, int) or isinstance(arm.runs, bool) or not (
                0 <= arm.runs <= MAX_RUNS):
            raise ConfigError(
                f"{where}: runs must be an integer in [1, {MAX_RUNS:,}] (or 0 for the study's), "
                f"got runs={shown(arm.runs)}"
            )
        if not _is_number(arm.minutes) or not 0 <= arm.minutes <= MAX_MINUTES:
            raise ConfigError(
                f"{where}: minutes must be a number in (0, {MAX_MINUTES:g}] (0 for the "
                f"study's), got minutes={shown(arm.minutes)}"
            )
        if arm.minutes:
            _check_whole_bins(f"{where}: minutes", arm.minutes)
        try:
            if load:
                validate_params(arm.kind, arm.params, f"{where} params", study.task)
        except ConfigError:
            raise
        except ValueError as error:
            raise ConfigError(f"{where}: {error}") from None


def _check_whole_bins(name: str, minutes: float) -> None:
    """A run's game time must be whole 0.2 s bins: its run file holds one reward per bin."""
    bins = minutes * 60 / BIN_SECONDS
    if abs(bins - round(bins)) > 1e-6 or round(bins) < 1:
        nearest = max(1, round(bins)) * BIN_SECONDS / 60
        raise ConfigError(
            f"{name} must be a whole number of {BIN_SECONDS:g} s reward bins (a multiple of "
            f"1/{round(60 / BIN_SECONDS)} game minute, e.g. {nearest:.4g}), got "
            f"{name.rsplit(' ', 1)[-1]}={shown(minutes)}"
        )


def describe_changes(old: Any, new: Any, path: str = "") -> list[str]:
    """Differences between two resolved configs, one line per changed leaf."""
    if isinstance(old, dict) and isinstance(new, dict):
        lines = []
        for key in sorted(set(old) | set(new), key=str):
            where = f"{path}.{key}" if path else str(key)
            if key not in old:
                lines.append(f"{where}: added ({new[key]!r})")
            elif key not in new:
                lines.append(f"{where}: removed (was {old[key]!r})")
            else:
                lines += describe_changes(old[key], new[key], where)
        return lines
    if isinstance(old, list) and isinstance(new, list) and path.endswith("arms"):
        old_by = {a.get("name"): a for a in old}
        new_by = {a.get("name"): a for a in new}
        return describe_changes(old_by, new_by, path)
    if old != new:
        return [f"{path}: {old!r} -> {new!r}"]
    return []
