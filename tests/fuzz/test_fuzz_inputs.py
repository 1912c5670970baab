"""Property-based fuzzing of the rest of what the project reads: agent files and checkpoints
edited with their digests recomputed, study.json, grids, and every flag of the command line.

Allowed outcomes: the input is taken and sound, or one clear error (AgentFileError,
CheckpointError, ConfigError; on the command line exit 2 and one line naming the flag or file),
never a traceback, a hang or another exception. Bounded: few examples, no deadline.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("hypothesis")
import torch
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from neorl_torch.agent.config import AgentConfig
from neorl_torch.cli import main
from neorl_torch.config import CheckpointError, ConfigError
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.playback import load_agent
from neorl_torch.studies.grid import expand_arm
from neorl_torch.studies.runs import stored_study
from neorl_torch.train.agent_file import (
    AgentFileError,
    config_digest,
    state_digest,
)
from neorl_torch.train.checkpoint import read_checkpoint_file, write_checkpoint_file
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.neorl_saved import neorl_payloads, saved_config
from neorl_torch.train.trainer import NeoRLTrainer

FEW = settings(max_examples=25, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture])

#: Values a hostile file may hold where a field is, of every kind.
scalar = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 100), st.integers(-(10**20), 10**20),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
)
anything = st.recursive(scalar, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=4), inner, max_size=3)),
    max_leaves=5)

WORLD = WaterWorldConfig()
_SAVED: dict[str, object] = {}


def _neorl_payload() -> dict:
    if not _SAVED:
        config = TrainConfig(name="f", runs=1, minutes=0.1, seed=3,
                             agent=AgentConfig(modalities=["pc"], resolutions=[2, 3]))
        trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False)
        params = {"agent": {"modalities": ["pc"], "resolutions": [2, 3]}}
        saved = saved_config("f", "waterworld", params, WORLD, 3, 0.1, trainer.agent)
        _SAVED["payload"] = neorl_payloads(trainer.agent, saved, [0], 0)[0]
    return copy.deepcopy(_SAVED["payload"])


def _paths(tree: dict, where: tuple = (), into_config: bool = True) -> list[tuple]:
    """Every key path to a node of the tree (tensor names hold dots, so paths are tuples)."""
    out = []
    for key, value in tree.items():
        path = (*where, key)
        out.append(path)
        if isinstance(value, dict) and value and (into_config or key != "config"):
            out += _paths(value, path, into_config)
    return out


def _set(tree: dict, path: tuple, value: object) -> None:
    node = tree
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value


EDITABLE = [p for p in _paths({k: v for k, v in _neorl_payload().items()
                               if k in ("config", "run", "steps", "state", "shared")})]


@FEW
@given(path=st.sampled_from(EDITABLE), value=st.one_of(
    anything, st.builds(torch.zeros, st.integers(0, 5)),
    st.just(torch.tensor(float("nan"))), st.just(torch.ones(3, dtype=torch.int64))))
@example(path=("config", "world"), value=None)  # issue 23: config without a world
@example(path=("config", "kind"), value="dqn")  # a neoRL state labelled dqn
@example(path=("config", "world", "num_creeps"), value=10**7)  # hung at 2 GB
@example(path=("config", "params", "agent", "resolutions"), value=[1000])  # 16 TB
@example(path=("run",), value="x")
@example(path=("shared",), value={})
@example(path=("config", "kind"), value=torch.tensor(float("nan")))  # found: a tensor in config
def test_an_agent_file_edited_with_its_digests_is_loaded_soundly_or_refused(path, value):
    payload = _neorl_payload()
    _set(payload, path, value)
    if isinstance(payload.get("config"), dict):
        try:
            payload["config_sha256"] = config_digest(payload["config"])
        except TypeError:  # a tensor in the config: its digest cannot be recomputed
            pass
    if all(isinstance(payload.get(k), dict) and all(torch.is_tensor(t) for t in payload[k].values())
           for k in ("state", "shared")):
        payload["state_sha256"] = state_digest(payload["state"], payload["shared"])
    folder = Path(tempfile.mkdtemp(prefix="fuzz-"))
    file = folder / "run_0000.pt"
    torch.save(payload, file)
    try:
        agent = load_agent(file)
    except AgentFileError as error:
        assert str(file) in str(error) and len(str(error)) < 1000, error
        return
    assert agent.num_runs == 1 and agent.kind == "neorl"
    for tensor in agent.policy.state_dict().values():
        assert not tensor.is_floating_point() or bool(torch.isfinite(tensor).all())


_TRAIN: dict[str, object] = {}


def _trained(tmp: Path) -> tuple[TrainConfig, dict]:
    if not _TRAIN:
        config = TrainConfig(name="f", runs=1, minutes=0.05, seed=3, checkpoint_every_seconds=0,
                             agent=AgentConfig(modalities=["pc"], resolutions=[2, 3]))
        out = Path(tempfile.mkdtemp(prefix="fuzz-"))
        NeoRLTrainer(config, out, tensorboard=False, progress=False).train()
        _TRAIN.update(config=config, state=read_checkpoint_file(out / "checkpoint.pt"))
    return _TRAIN["config"], copy.deepcopy(_TRAIN["state"])


@FEW
@given(data=st.data(), value=st.one_of(
    anything, st.builds(lambda n: np.zeros(n), st.integers(0, 4)),
    st.just(np.full((1, 4, 4), np.nan)), st.builds(torch.zeros, st.integers(0, 4))))
def test_a_plain_checkpoint_edited_by_hand_resumes_soundly_or_is_refused(data, value):
    config, state = _trained(Path(tempfile.mkdtemp()))
    paths = [p for p in _paths(state, into_config=False) if p != ("version",)]
    _set(state, data.draw(st.sampled_from(paths)), value)
    out = Path(tempfile.mkdtemp(prefix="fuzz-"))
    write_checkpoint_file(out / "checkpoint.pt", state)
    trainer = NeoRLTrainer(config, out, tensorboard=False, progress=False)
    try:
        result = trainer.train()
    except CheckpointError as error:
        assert str(out / "checkpoint.pt") in str(error) and len(str(error)) < 1000, error
        return
    assert result.rewards.shape == (1, 15) and np.isfinite(result.rewards).all()


@FEW
@given(key=st.sampled_from(["name", "runs", "minutes", "seed", "task", "env", "arms",
                            "save_agents", "logger", "chunk_runs", "colour"]),
       value=anything)
@example(key="runs", value=10**12)  # issue 23: hung silently
def test_a_study_json_edited_by_hand_is_read_soundly_or_refused(tmp_path_factory, key, value):
    out = tmp_path_factory.mktemp("study")
    good = {"name": "s", "runs": 2, "minutes": 1.0, "seed": 0, "task": "waterworld",
            "env": dataclasses.asdict(WORLD), "chunk_runs": 0, "description": "",
            "save_agents": False, "save_replay": False, "logger": "tensorboard",
            "arms": [{"name": "A", "kind": "random", "params": {}, "runs": 2, "minutes": 1.0}]}
    good[key] = value
    (out / "study.json").write_text(json.dumps(good))
    try:
        study = stored_study(out)
    except ConfigError as error:
        assert len(str(error)) < 1000, error
        return
    assert 1 <= study.runs <= 100_000 and math.isfinite(study.minutes)


@FEW
@given(grid=st.dictionaries(st.sampled_from(["agent.alpha", "agent.gamma", "agent.epsilon",
                                             "agent.resolutions", "x", "", "agent..a"]),
                            st.one_of(st.lists(anything, max_size=4), anything), max_size=3))
@example(grid={"agent.alpha": [0.1] * 100, "agent.gamma": [0.9] * 100, "agent.epsilon": [0.1]
               * 100})  # issue 23: 10**6 arms did not finish loading
def test_a_grid_expands_soundly_or_is_refused(grid):
    arm = {"name": "G", "kind": "neorl", "params": {}, "grid": grid}
    try:
        arms = expand_arm(arm, "arms[0]", "waterworld")
    except ConfigError as error:
        assert len(str(error)) < 2000, error
        return
    assert 1 <= len(arms) <= 10_000
    assert len({a["name"] for a in arms}) == len(arms)


# ---------------------------------------------------------------------- every CLI flag
flag_value = st.one_of(
    st.sampled_from(["0", "-1", "nan", "inf", "-inf", "1e9", "1e400", "", " ", "x", "cuda",
                     "cuda:99", "cpu", "1", "0.5", "1e-9", "10**7", "3", "dqn=2", "1-2",
                     "--", "-", "a=b", "dqn=-1"]),
    st.integers(-(10**6), 10**12).map(str), st.floats(allow_nan=True).map(repr),
    st.text(alphabet=st.characters(blacklist_categories=["Cs"]), max_size=5),
)


def _exit(argv: list[str], capsys) -> tuple[int, str]:
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as error:  # argparse: usage and one error line
        code = error.code
    return code, capsys.readouterr().err


PLAYBACK_FLAGS = {"eval": ["--minutes", "--desire", "--seed", "--run", "--device"],
                  "watch": ["--seconds", "--fps", "--desire", "--seed", "--grid", "--device",
                            "--run"]}


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(command=st.sampled_from(["eval", "watch"]), data=st.data(), value=flag_value)
def test_every_playback_flag_is_checked_before_any_file(tmp_path, capsys, command, data, value):
    flag = data.draw(st.sampled_from(PLAYBACK_FLAGS[command]))
    missing = tmp_path / "no-such-agent.pt"
    argv = [command, str(missing)]
    if command == "watch":
        argv += ["--out", str(tmp_path / "v.gif")] + (["--run", "0"] if flag != "--run" else [])
    argv += [flag, value] + ([value] if flag == "--desire" else [])
    code, err = _exit(argv, capsys)
    assert code == 2 and "Traceback" not in err, (argv, err)
    assert flag in err or "no-such-agent.pt" in err or "argument" in err, (argv, err)
    assert not (tmp_path / "v.gif").exists()


TRAIN_FLAGS = ["--runs", "--minutes", "--seed", "--device"]
STUDY_FLAGS = ["--runs", "--minutes", "--workers", "--retries", "--device", "--chunk-cpus",
               "--address", "--backend"]


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(command=st.sampled_from(["train", "study", "plot"]), data=st.data(), value=flag_value)
@example(command="study", data=None, value="-1")
def test_every_train_study_and_plot_flag_gives_a_result_or_one_clear_error(
        tmp_path_factory, capsys, command, data, value):
    tmp = tmp_path_factory.mktemp("cli")
    config = tmp / "c.yaml"
    blocker = tmp / "file"  # every valid combination stops at "--out is a file"
    blocker.write_text("x")
    if command == "plot":
        flag = "--window"
        argv = ["plot", str(tmp / "no-study"), flag, value]
    elif command == "train":
        config.write_text("runs: 1\nminutes: 0.05\n")
        flag = data.draw(st.sampled_from(TRAIN_FLAGS)) if data else "--runs"
        argv = ["train", "--config", str(config), "--out", str(blocker), flag, value]
    else:
        config.write_text("name: s\nruns: 1\nminutes: 0.05\narms: [{name: A, kind: random}]\n")
        flag = data.draw(st.sampled_from(STUDY_FLAGS)) if data else "--retries"
        argv = ["study", str(config), "--out", str(blocker), flag, value]
    code, err = _exit(argv, capsys)
    assert code == 2 and "Traceback" not in err, (argv, err)
    lines = [line for line in err.splitlines() if line.strip()]
    if lines[0].startswith("usage:"):  # argparse: its usage, then one line naming the flag
        assert "error: argument" in lines[-1] and len(err) < 2000, err
    else:
        assert len(lines) == 1 and len(err) < 2000, err
