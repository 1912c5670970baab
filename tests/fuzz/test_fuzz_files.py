"""Property-based fuzzing of what the project reads from disk: study and train configs generated
from their typed schema (valid and broken), YAML text, run files and checkpoints cut or
overwritten at random offsets.

Allowed outcomes: the input is taken (and then it is sound: folder names stay inside the study,
the resolved config round-trips through study.json), or a ConfigError / CheckpointError naming
the file; a damaged run file reads as missing (its run is done again), never as other numbers.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("hypothesis")
import torch
from hypothesis import example, given
from hypothesis import strategies as st

from neorl_torch.agent.config import AgentConfig
from neorl_torch.config import CheckpointError, ConfigError, read_yaml
from neorl_torch.studies.runs import read_run, write_run
from neorl_torch.studies.spec import StudySpec, load_study, study_from_dict
from neorl_torch.train.config import TrainConfig, load_train_config
from neorl_torch.train.trainer import read_checkpoint_file, write_checkpoint_file

#: Plain values YAML can hold, of every kind.
scalar = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 100), st.integers(-(10**20), 10**20),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(0.01, 50.0),
    st.text(max_size=6),
)
anything = st.recursive(scalar, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=4), inner, max_size=3)),
    max_leaves=6)

arm_names = st.one_of(st.sampled_from(["A", "B", ".", "..", "a/b", " ", "", "x" * 30]),
                      st.text(max_size=6), st.integers(0, 999), st.none())
kinds = st.one_of(st.sampled_from(["random", "chase", "neorl", "dqn", "linear-q", "ppo"]),
                  anything)
arm = st.fixed_dictionaries(
    {"name": arm_names, "kind": kinds},
    optional={"runs": anything, "minutes": anything, "params": anything, "colour": anything},
)
study_config = st.fixed_dictionaries(
    {"arms": st.one_of(st.lists(arm, min_size=1, max_size=3), anything)},
    optional={
        "name": st.one_of(st.sampled_from(["s", "..", "a b"]), anything),
        "runs": anything, "minutes": anything, "seed": anything, "chunk_runs": anything,
        "task": st.one_of(st.sampled_from(["waterworld", "watermaze"]), anything),
        "env": st.one_of(st.fixed_dictionaries({}, optional={
            "world_size": anything, "steps_per_second": anything, "num_creeps": anything}),
            anything),
        "description": anything, "extra": anything,
    },
)

TRAIN_FIELDS = [f.name for f in dataclasses.fields(TrainConfig)]
AGENT_FIELDS = [f.name for f in dataclasses.fields(AgentConfig)]
train_config = st.dictionaries(
    st.sampled_from([*TRAIN_FIELDS, "colour"]),
    st.one_of(anything, st.dictionaries(st.sampled_from([*AGENT_FIELDS, "x"]), anything,
                                        max_size=3)),
    max_size=5,
)


def _write(text: str) -> Path:
    folder = Path(tempfile.mkdtemp(prefix="fuzz-"))
    path = folder / "c.yaml"
    path.write_text(text)
    return path


def _dump(data: object) -> str:
    return yaml.safe_dump(data, allow_unicode=True)


@given(data=study_config)
def test_study_configs_are_taken_soundly_or_refused_naming_the_file(data):
    path = _write(_dump(data))
    try:
        study = load_study(path)
    except ConfigError as error:
        assert str(error).startswith(f"{path}"), error
        return
    assert isinstance(study, StudySpec)
    for a in study.arms:
        assert a.slug not in (".", "..") and "/" not in a.slug
        assert study.arm_runs(a) >= 1 and math.isfinite(study.arm_minutes(a))
        assert study.arm_minutes(a) > 0
    resolved = study.resolved()
    again = study_from_dict(json.loads(json.dumps(resolved)), resolved=True)
    assert again.resolved() == resolved


@given(data=train_config)
def test_train_configs_are_taken_or_refused_naming_the_file(data):
    path = _write(_dump(data))
    try:
        config = load_train_config(path)
    except ConfigError as error:
        assert str(error).startswith(f"{path}") or f"{str(path)!r}" in str(error), error
        return
    assert config.runs >= 1 and math.isfinite(config.minutes) and config.total_steps >= 1


@given(text=st.text(max_size=60))
def test_any_text_is_a_mapping_or_a_config_error(text):
    path = _write(text)
    try:
        data = read_yaml(path)
    except ConfigError as error:
        assert str(path) in str(error)
        return
    assert isinstance(data, dict)


def _damaged(raw: bytes, cut: int | None, offset: int, patch: bytes) -> bytes:
    if cut is not None:
        return raw[: cut % (len(raw) + 1)]
    i = offset % len(raw)
    return raw[:i] + patch + raw[i + len(patch) :]


_RUN = {}


def _run_file() -> tuple[bytes, dict]:
    if not _RUN:
        path = Path(tempfile.mkdtemp(prefix="fuzz-")) / "run_0000.npz"
        rewards = np.random.default_rng(0).integers(-2, 3, 50).astype(np.float32)
        write_run(path, rewards, {"version": 1, "fingerprint": "abc", "run": 0},
                  green=np.arange(5), red=np.arange(5))
        _RUN.update(raw=path.read_bytes(), data=read_run(path, "abc", 50))
    return _RUN["raw"], _RUN["data"]


@given(cut=st.one_of(st.none(), st.integers(0, 10**6)), offset=st.integers(0, 10**6),
       patch=st.binary(min_size=1, max_size=8))
# Found by the thorough profile: a damaged zip directory dropped the catches (green, red) from
# a file whose rewards and meta still read fine.
@example(cut=None, offset=149521, patch=b"\x01")
@example(cut=None, offset=1328, patch=b"\x00")
def test_a_damaged_run_file_reads_as_missing_never_as_other_numbers(cut, offset, patch):
    raw, good = _run_file()
    path = Path(tempfile.mkdtemp(prefix="fuzz-")) / "run_0000.npz"
    path.write_bytes(_damaged(raw, cut, offset, patch))
    data = read_run(path, "abc", 50)
    if data is not None:
        np.testing.assert_array_equal(data["rewards"], good["rewards"])
        assert data["meta"] == good["meta"]
        np.testing.assert_array_equal(data["green"], good["green"])


_CKPT = {}


def _checkpoint() -> tuple[bytes, str, dict]:
    if not _CKPT:
        path = Path(tempfile.mkdtemp(prefix="fuzz-")) / "checkpoint.pt"
        state = {"version": 2, "step": 7, "w": torch.arange(200, dtype=torch.float32),
                 "rng": np.random.default_rng(1).bit_generator.state}
        write_checkpoint_file(path, state)
        _CKPT.update(raw=path.read_bytes(), digest=(path.parent / "checkpoint.pt.sha256")
                     .read_text(), state=state)
    return _CKPT["raw"], _CKPT["digest"], _CKPT["state"]


@given(cut=st.one_of(st.none(), st.integers(0, 10**6)), offset=st.integers(0, 10**6),
       patch=st.binary(min_size=1, max_size=8), damage_checksum=st.booleans())
def test_a_damaged_checkpoint_is_named_never_loaded_with_other_values(cut, offset, patch,
                                                                       damage_checksum):
    raw, digest, good = _checkpoint()
    path = Path(tempfile.mkdtemp(prefix="fuzz-")) / "checkpoint.pt"
    checksum = path.parent / "checkpoint.pt.sha256"
    if damage_checksum:
        path.write_bytes(raw)
        checksum.write_bytes(_damaged(digest.encode(), cut, offset, patch))
    else:
        path.write_bytes(_damaged(raw, cut, offset, patch))
        checksum.write_text(digest)
    try:
        state = read_checkpoint_file(path)
    except CheckpointError as error:
        assert str(path) in str(error)
        return
    assert state["step"] == good["step"] and torch.equal(state["w"], good["w"])
    assert state["rng"] == good["rng"]
