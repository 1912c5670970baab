"""Run files: one ``.npz`` per finished run, written atomically, read back only when intact.

``runs/<arm>/run_0007.npz`` holds the run's reward per 0.2 s bin, its catches and a meta record
(version, the arm's config fingerprint, chunk, speed). :func:`read_run` returns None for a
missing, corrupt, partial or foreign file, so that the run is done again.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.config import ConfigError
from neorl_torch.studies.spec import ArmSpec, StudySpec, describe_changes, study_from_dict
from neorl_torch.train.metrics import (
    BIN_SECONDS,
)

RUN_FILE_VERSION = 1
#: The arrays a run file may hold.
_RUN_ARRAYS = {"rewards", "meta", "green", "red"}


# ---------------------------------------------------------------------- run files
def run_path(out: Path, arm: ArmSpec, run: int) -> Path:
    """Where run ``run`` of an arm lives in the study folder ``out``."""
    return out / "runs" / arm.slug / f"run_{run:04d}.npz"


#: Arm kinds whose runs learn, and so save agents.
LEARNING_KINDS = ("neorl", "dqn", "linear-q", "ppo")


def agent_path(out: Path, arm: ArmSpec, run: int) -> Path:
    """Where run ``run`` of an arm keeps its saved agent (with ``save_agents``)."""
    return out / "agents" / arm.slug / f"run_{run:04d}.pt"


def agent_config(study: StudySpec, arm: ArmSpec) -> dict[str, Any] | None:
    """The config an arm's saved agents carry (None for kinds that do not learn)."""
    if arm.kind not in LEARNING_KINDS:
        return None
    return {"kind": arm.kind, "arm": arm.name, "task": study.task, "params": arm.params,
            "world": dataclasses.asdict(study.world()), "seed": study.arm_seed(arm),
            "minutes": float(study.arm_minutes(arm))}


def agent_file_ok(out: Path, arm: ArmSpec, run: int, expected: dict[str, Any] | None) -> bool:
    """Whether run ``run``'s agent file is there, sound, and saved for this arm's config."""
    if expected is None:
        return True
    from neorl_torch.train.agent_file import AgentFileError, read_agent_file

    try:
        payload = read_agent_file(agent_path(out, arm, run))
    except AgentFileError:
        return False
    config = {k: v for k, v in payload["config"].items() if k != "encoder"}
    return payload["run"] == run and config == json.loads(json.dumps(expected))


def arm_fingerprint(study: StudySpec, arm: ArmSpec) -> str:
    """A checksum of what determines an arm's runs (its config, env, seed, minutes)."""
    resolved = {
        "arm": {"name": arm.name, "kind": arm.kind, "params": arm.params},
        "env": dataclasses.asdict(study.world()),
        "seed": study.arm_seed(arm),
        "minutes": study.arm_minutes(arm),
    }
    return f"{zlib.crc32(json.dumps(resolved, sort_keys=True).encode()):08x}"


def expected_bins(study: StudySpec, arm: ArmSpec) -> int:
    """0.2 s bins of a complete run of the arm."""
    return round(study.arm_minutes(arm) * 60 / BIN_SECONDS + 1e-9)


def write_run(path: Path, rewards: np.ndarray, meta: dict[str, Any],
              green: np.ndarray | None = None, red: np.ndarray | None = None) -> None:
    """Write one run's file atomically (temporary file in the same folder, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    arrays = {"rewards": np.asarray(rewards, dtype=np.float32), "meta": np.array(json.dumps(meta))}
    if green is not None:
        arrays["green"] = np.asarray(green, dtype=np.int32)
    if red is not None:
        arrays["red"] = np.asarray(red, dtype=np.int32)
    # The arrays written, in the meta record the zip's CRC guards: a damaged zip directory can
    # drop entries (the catches) from a file that otherwise reads fine.
    arrays["meta"] = np.array(json.dumps({**meta, "arrays": sorted(arrays)}))
    np.savez(buffer, **arrays)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as handle:
            handle.write(buffer.getvalue())
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as error:
        tmp.unlink(missing_ok=True)  # no stray .tmp left behind
        raise OSError(error.errno, error.strerror, str(path)) from None


def read_run(path: Path, fingerprint: str, nbins: int) -> dict[str, Any] | None:
    """A run file's contents, or None if it is missing, corrupt, partial or from another config."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            # The zip's CRCs guard the arrays, not the names in its directory: a damaged name
            # would make the catches vanish from a run that otherwise reads fine.
            names = set(data.files)
            if not {"rewards", "meta"} <= names <= _RUN_ARRAYS:
                return None
            rewards = np.asarray(data["rewards"], dtype=np.float64)
            meta = json.loads(str(data["meta"]))
            if "arrays" in meta and set(meta["arrays"]) != names:
                return None
            green = data["green"].copy() if "green" in data else None
            red = data["red"].copy() if "red" in data else None
    except Exception:
        return None
    if (
        meta.get("version") != RUN_FILE_VERSION
        or meta.get("fingerprint") != fingerprint
        or rewards.shape != (nbins,)
        or not np.isfinite(rewards).all()
    ):
        return None
    return {"rewards": rewards, "meta": meta, "green": green, "red": red}


# ---------------------------------------------------------------------- the study folder
def read_study_json(path: Path) -> dict[str, Any]:
    """A study folder's ``study.json`` as a mapping; ConfigError names a damaged one."""
    try:
        data = json.loads(path.read_text())
    except UnicodeDecodeError:
        raise ConfigError(f"{path} is not a study.json (not UTF-8 text)") from None
    except json.JSONDecodeError as error:
        raise ConfigError(
            f"{path}, line {error.lineno}, column {error.colno}: not valid JSON ({error.msg}); "
            f"a study folder's study.json is written by 'neorl-torch study'"
        ) from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a study (a JSON object), got a {type(data).__name__}")
    return data


def stored_study(out: Path) -> StudySpec:
    """The study of an output folder, from its ``study.json``, checked like a config."""
    path = out / "study.json"
    if not path.is_file():
        raise ConfigError(f"{out} holds no study.json; is it a study output folder?")
    data = read_study_json(path)
    try:
        study = study_from_dict(data, resolved=True)
    except (ConfigError, TypeError) as error:
        raise ConfigError(f"{path}: {error}") from None
    # Compared as JSON holds it (a tuple such as the maze's platform_position reads back a list).
    # A study.json written before a field existed lacks it: it reads with the field's default.
    resolved = json.loads(json.dumps(study.resolved()))
    data = with_defaults(data, resolved)
    if resolved != data:
        changes = describe_changes(data, resolved)
        raise ConfigError(f"{path} was edited: {'; '.join(changes)}")
    return study


def with_defaults(stored: Any, resolved: Any) -> Any:
    """``stored`` with the keys only ``resolved`` has, at any depth, taken from ``resolved``.

    ``resolved`` is what ``stored`` resolves to (its defaults filled in), so a ``study.json``
    written before newer study, world or arm fields existed compares equal to its resolution;
    a value that was edited still differs.
    """
    if isinstance(stored, dict) and isinstance(resolved, dict):
        return {**resolved, **{k: with_defaults(v, resolved[k]) if k in resolved else v
                               for k, v in stored.items()}}
    if isinstance(stored, list) and isinstance(resolved, list) and len(stored) == len(resolved):
        return [with_defaults(a, b) for a, b in zip(stored, resolved, strict=True)]
    return stored


def unmatched_reason(study: StudySpec, out: Path, arm: ArmSpec) -> str:
    """Why an arm's run files on disk are not used (empty if none is there)."""
    folder = out / "runs" / arm.slug
    present = sorted(folder.glob("run_*.npz")) if folder.is_dir() else []
    if not present:
        return "no run files"
    fingerprint, nbins = arm_fingerprint(study, arm), expected_bins(study, arm)
    reasons = set()
    for path in present:
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                shape = data["rewards"].shape
        except Exception:
            reasons.add("unreadable")
            continue
        if meta.get("fingerprint") != fingerprint:
            reasons.add("written for another config of the arm")
        elif shape != (nbins,):
            reasons.add(f"{shape[0] if shape else 0} bins instead of {nbins}")
    return f"{len(present)} run files, none usable ({', '.join(sorted(reasons)) or 'invalid'})"
