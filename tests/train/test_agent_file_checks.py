"""The agent files' checks one at a time: each refuses the one thing it is there for.

A damaged file usually fails several checks at once, so tests of damaged files cannot tell
whether each check works; here every file is sound except for the one field a check guards.
"""

import json

import pytest
import torch

from neorl_torch.studies.runs import agent_file_ok, agent_path
from neorl_torch.studies.spec import ArmSpec
from neorl_torch.train.agent_file import (
    AgentFileError,
    check_fits,
    config_digest,
    make_payload,
    read_agent_file,
    write_agent_file,
)

CONFIG = {"kind": "linear-q", "arm": "LQ", "task": "waterworld", "params": {"alpha": 0.1},
          "world": {"num_creeps": 3}, "seed": 7, "minutes": 1.0}
STATE = {"weights": torch.arange(12, dtype=torch.float32).view(3, 4)}


def _payload(run=0, config=CONFIG):
    return make_payload(config, run=run, steps=300, state=STATE)


def test_a_study_refuses_a_runs_agent_file_found_under_another_runs_number(tmp_path):
    arm = ArmSpec(name="LQ", kind="linear-q")
    write_agent_file(agent_path(tmp_path, arm, 0), _payload(run=0))
    assert agent_file_ok(tmp_path, arm, 0, CONFIG)
    # run 0's sound file copied to where run 1's belongs: not run 1's agent
    write_agent_file(agent_path(tmp_path, arm, 1), _payload(run=0))
    assert not agent_file_ok(tmp_path, arm, 1, CONFIG)
    write_agent_file(agent_path(tmp_path, arm, 1), _payload(run=1))
    assert agent_file_ok(tmp_path, arm, 1, CONFIG)


def test_a_study_refuses_an_agent_file_saved_for_another_config(tmp_path):
    arm = ArmSpec(name="LQ", kind="linear-q")
    write_agent_file(agent_path(tmp_path, arm, 0), _payload())
    assert not agent_file_ok(tmp_path, arm, 0, {**CONFIG, "seed": 8})


def test_a_tensor_of_another_dtype_does_not_fit(tmp_path):
    check_fits("a.pt", STATE, {"weights": STATE["weights"].clone()})  # fits
    with pytest.raises(AgentFileError, match=r"'weights' is torch.float64 \[3, 4\] where the "
                                             r"config builds torch.float32 \[3, 4\]"):
        check_fits("a.pt", STATE, {"weights": STATE["weights"].double()})
    with pytest.raises(AgentFileError, match=r"torch.float32 \[4, 3\] where"):
        check_fits("a.pt", STATE, {"weights": STATE["weights"].view(4, 3)})


def test_a_config_edited_without_its_digest_is_refused(tmp_path):
    path = tmp_path / "run_0000.pt"
    payload = _payload()
    write_agent_file(path, payload)
    assert read_agent_file(path)["config"] == CONFIG
    edited = {**payload, "config": {**CONFIG, "params": {"alpha": 0.9}}}  # digest left as it was
    write_agent_file(path, edited)
    with pytest.raises(AgentFileError, match="its config does not match its digest"):
        read_agent_file(path)
    # edited together with its digest it reads (the digest detects accidents, not intent)
    edited["config_sha256"] = config_digest(edited["config"])
    write_agent_file(path, edited)
    assert read_agent_file(path)["config"]["params"] == {"alpha": 0.9}
    assert json.loads(json.dumps(read_agent_file(path)["config"])) == edited["config"]
