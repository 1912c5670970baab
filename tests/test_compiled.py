"""The one switch between reference code and compiled twins (neorl_torch.compiled).

Each component takes ``implementation=`` (and the old per-component names as deprecated
aliases), follows the process default of NEORL_TORCH_IMPLEMENTATION, and says once, naming the
reason, where a setup makes it run its reference instead of its compiled twin.
"""

import logging
import re

import pytest

from neorl_torch import compiled
from neorl_torch.agent.config import AgentConfig, build_agent
from neorl_torch.agent.ovf import OVFLayer
from neorl_torch.agent.policy import NeoRLAgent
from neorl_torch.config import ConfigError
from neorl_torch.envs.engine import WaterWorldEngine
from neorl_torch.envs.torchrl_env import WaterWorldTorchEnv
from neorl_torch.nres.modalities import PlaceCells
from neorl_torch.nres.tile_map import MultiResolutionMap
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.lean import lean_unsupported_reason
from neorl_torch.train.trainer import NeoRLTrainer

VARIABLE = compiled.ENVIRONMENT_VARIABLE


@pytest.fixture(autouse=True)
def _no_default(monkeypatch):
    monkeypatch.setenv(VARIABLE, "")  # unset (and restored after, whatever a test sets)
    monkeypatch.setattr(compiled, "_NOTED", set())


def _map():
    return MultiResolutionMap((2, 3), 0.0, 1.0)


def test_the_default_is_compiled_and_the_environment_variable_changes_it(monkeypatch):
    assert compiled.resolve() == "compiled"
    assert compiled.resolve("reference") == "reference"
    monkeypatch.setenv(VARIABLE, "reference")
    assert compiled.resolve() == "reference"
    assert compiled.resolve("compiled") == "compiled"  # an explicit value wins


def test_bad_values_name_the_parameter_or_the_variable(monkeypatch):
    with pytest.raises(ValueError, match=re.escape("implementation='numba'")):
        compiled.resolve("numba")
    monkeypatch.setenv(VARIABLE, "fast")
    with pytest.raises(ValueError, match=f"{VARIABLE} must be one of .* got 'fast'"):
        compiled.resolve()


def test_every_component_follows_the_process_default(monkeypatch):
    monkeypatch.setenv(VARIABLE, "reference")
    engine = WaterWorldEngine(num_worlds=2, seed=0)
    assert (engine.implementation, engine.physics) == ("reference", "pymunk")
    assert OVFLayer(_map()).backend == "torch"
    env = WaterWorldTorchEnv(2, seed=0)
    assert env.engine.physics == "pymunk"
    monkeypatch.setenv(VARIABLE, "compiled")
    assert WaterWorldEngine(num_worlds=2, seed=0).physics == "numba"
    assert OVFLayer(_map()).backend == "numba"


def test_the_old_names_are_deprecated_aliases():
    with pytest.warns(DeprecationWarning, match="physics='pymunk' is a deprecated alias"):
        assert WaterWorldEngine(physics="pymunk").implementation == "reference"
    with pytest.warns(DeprecationWarning, match="backend='torch' is a deprecated alias"):
        assert OVFLayer(_map(), backend="torch").backend == "torch"
    with pytest.warns(DeprecationWarning, match="backend='numba'"):
        agent = NeoRLAgent([PlaceCells(100.0, (2, 3))], 1, backend="numba")
    assert agent.layers["pc"].backend == "numba"
    with pytest.raises(ValueError, match="contradicts implementation='compiled'"), \
            pytest.warns(DeprecationWarning):
        WaterWorldEngine(physics="pymunk", implementation="compiled")
    with pytest.raises(ValueError, match=re.escape("got physics='box2d'")):
        WaterWorldEngine(physics="box2d")


def test_a_configs_backend_still_decides_over_the_default(monkeypatch):
    monkeypatch.setenv(VARIABLE, "reference")
    world = TrainConfig().world_config()
    agent = build_agent(AgentConfig(modalities=["pc"], backend="numba"), [0], 0, world)
    assert agent.layers["pc"].backend == "numba"
    agent = build_agent(AgentConfig(modalities=["pc"]), [0], 0, world)
    assert agent.layers["pc"].backend == "torch"


def test_a_fallback_is_said_once_with_its_reason(caplog):
    with caplog.at_level(logging.WARNING, logger="neorl_torch.compiled"):
        for _ in range(3):
            compiled.note_fallback("OVF layer", "its weights are on cuda")
        compiled.note_fallback("OVF layer", "numba is not installed")
    messages = [r.getMessage() for r in caplog.records]
    assert messages == [
        "OVF layer: runs the reference code, not its compiled twin: its weights are on cuda",
        "OVF layer: runs the reference code, not its compiled twin: numba is not installed",
    ]


def test_a_recording_block_collects_every_fallback_noted_in_it_once_in_order(caplog):
    compiled.note_fallback("OVF layer", "its weights are on cuda")  # logged before the block
    with compiled.recording_fallbacks() as outer:
        compiled.note_fallback("OVF layer", "its weights are on cuda")
        with compiled.recording_fallbacks() as inner:
            compiled.note_fallback("dqn", "no prioritized")
            compiled.note_fallback("dqn", "no prioritized")
        compiled.note_fallback("linear-q", "the device is cuda")
    compiled.note_fallback("after", "the block")
    assert inner == [("dqn", "no prioritized")]
    assert outer == [("OVF layer", "its weights are on cuda"), ("dqn", "no prioritized"),
                     ("linear-q", "the device is cuda")]
    assert compiled._RECORDING == []  # closed blocks record nothing more


def test_a_study_chunk_hands_back_what_ran_its_reference_and_why():
    from neorl_torch.envs.config import WaterWorldConfig
    from neorl_torch.studies.arms import run_chunk
    from neorl_torch.train.chunks import ChunkRequest

    def request(kind, params, implementation_note):
        return ChunkRequest(arm=implementation_note, kind=kind, params=params, run_ids=[0],
                            seed=1, minutes=0.02, world=WaterWorldConfig())

    lean = run_chunk(request("dqn", {"observation": "vector", "hidden": 8}, "lean"))
    assert lean.reference_code == []
    with pytest.warns(UserWarning, match="no prioritized"):
        fallback = run_chunk(request("dqn", {"observation": "vector", "hidden": 8,
                                             "prioritized": True}, "prioritized"))
    assert fallback.reference_code == [
        "dqn (the torchrl loop, not the compiled loop): the compiled loop has no prioritized"]


def test_dqn_takes_the_switch_and_its_lean_is_a_deprecated_alias(monkeypatch):
    from neorl_torch.baselines import dqn
    from neorl_torch.envs.config import WaterWorldConfig
    from neorl_torch.train.chunks import ChunkRequest

    ran = []
    monkeypatch.setattr(dqn, "run_lean", lambda request, args: ran.append("compiled"))
    monkeypatch.setattr(dqn, "run_reference", lambda request, args: ran.append("reference"))
    request = ChunkRequest(arm="D", kind="dqn", params={"observation": "nres"}, run_ids=[0],
                           seed=1, minutes=0.02, world=WaterWorldConfig())
    dqn.run(request)
    dqn.run(request, implementation="reference")
    monkeypatch.setenv(VARIABLE, "reference")
    dqn.run(request)  # the process default
    monkeypatch.setenv(VARIABLE, "")
    with pytest.warns(DeprecationWarning, match="lean=False is a deprecated alias; use "
                                                "implementation='reference'"):
        dqn.run(request, lean=False)
    assert ran == ["compiled", "reference", "reference", "reference"]


def _config(**changes):
    return TrainConfig(name="switch", runs=2, minutes=0.02, seed=1,
                       agent=AgentConfig(modalities=["pc"], resolutions=[2, 3]),
                       value_map_every_minutes=0.0, checkpoint_every_seconds=1e9, **changes)


def test_the_trainer_says_why_it_runs_the_collector_loop(caplog):
    seen = []
    with caplog.at_level(logging.WARNING, logger="neorl_torch.compiled"):
        trainer = NeoRLTrainer(_config(), None, tensorboard=False, progress=False,
                               on_batch=lambda trainer, batch: seen.append(batch.batch_size))
        trainer.train()
    assert seen, "the Collector loop ran the callback"
    assert trainer.lean  # it wanted the lean loop ...
    (record,) = caplog.records  # ... and said once why it could not take it
    assert "NeoRLTrainer" in record.getMessage()
    assert "an on_batch callback reads every batch's TensorDict" in record.getMessage()


def test_a_training_config_takes_the_switch():
    trainer = NeoRLTrainer(_config(implementation="reference"), None, tensorboard=False,
                           progress=False)
    assert not trainer.lean
    assert trainer.env.engine.physics == "pymunk"
    assert trainer.agent.layers["pc"].backend == "torch"
    assert lean_unsupported_reason(trainer.env, trainer.agent) == \
        "the env's engine runs the pymunk reference"
    with pytest.raises(ConfigError, match="implementation must be one of"):
        _config(implementation="numba").validate()


def test_the_reference_gives_the_compiled_results_to_the_bit():
    # per-map coupling without extra maps: the OVF kernels do the reference's arithmetic exactly
    results = [NeoRLTrainer(_config(implementation=i), None, tensorboard=False,
                            progress=False).train() for i in compiled.IMPLEMENTATIONS]
    assert results[0].rewards.tobytes() == results[1].rewards.tobytes()
    assert (results[0].green == results[1].green).all()


def test_the_cli_option_sets_the_process_default(monkeypatch):
    import os

    from neorl_torch import cli

    called = {}

    def fake_study(args):
        called["value"] = os.environ.get(VARIABLE)
        return 0

    monkeypatch.setattr(cli, "_study", fake_study)
    assert cli.main(["study", "quickstart", "--implementation", "reference"]) == 0
    assert called["value"] == "reference"
    with pytest.raises(SystemExit):
        cli.main(["study", "quickstart", "--implementation", "numba"])
