"""The training loop: collector batches feed the OVFs, TensorBoard tags, exact resume."""

import re

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from neorl_torch.agent.config import AgentConfig
from neorl_torch.config import ConfigError, from_dict
from neorl_torch.train.config import TrainConfig, load_train_config
from neorl_torch.train.trainer import NeoRLTrainer


def _config(**changes):
    base = dict(
        name="t", runs=2, minutes=0.1, seed=3, checkpoint_every_seconds=0.0,
        value_map_every_minutes=0.05, agent=AgentConfig(modalities=["pc", "ovc"]),
    )
    base.update(changes)
    return TrainConfig(**base)


class _Stop(Exception):
    pass


def test_training_learns_ovfs_and_bins_rewards_per_0_2_seconds(tmp_path):
    trainer = NeoRLTrainer(_config(), tmp_path, progress=False, tensorboard=False)
    result = trainer.train()
    # 0.1 game minutes = 6 s = 30 bins of 0.2 s per run.
    assert result.rewards.shape == (2, 30)
    assert trainer.step == 300
    for layer in trainer.agent.layers.values():
        assert layer.weights.abs().sum() > 0  # the OVFs learned something from the batches


def test_tensorboard_event_files_hold_the_documented_tags(tmp_path):
    NeoRLTrainer(_config(), tmp_path, progress=False).train()
    events = EventAccumulator(str(tmp_path / "tb"), size_guidance={"scalars": 0, "images": 0})
    events.Reload()
    scalars = set(events.Tags()["scalars"])
    for tag in ("charts/proficiency", "charts/green_per_s", "charts/red_per_s",
                "losses/abs_td_error/pc", "losses/abs_td_error/ovc", "time/agent_steps_per_s"):
        assert tag in scalars, tag
    # One point per 0.2 s batch, against game steps.
    steps = [e.step for e in events.Scalars("charts/proficiency")]
    assert steps == list(range(10, 301, 10))
    images = events.Images("value_map/run0")
    # The 200 x 200 map and its 56 px colour bar.
    assert len(images) == 2 and images[0].width == 256 and images[0].height == 200
    # Hyperparameters through the HParams plugin (not a Markdown text).
    assert "_hparams_/session_start_info" in events.PluginTagToContent("hparams")


def test_stopped_run_resumes_from_checkpoint_with_the_same_results(tmp_path):
    config = _config(value_map_every_minutes=0.0)
    full = NeoRLTrainer(config, tmp_path / "full", progress=False, tensorboard=False).train()

    def stop_at(trainer, step):
        if step == 170:  # not a multiple of the 10-step bins' start: mid-run
            raise _Stop

    with pytest.raises(_Stop):
        NeoRLTrainer(config, tmp_path / "cut", progress=False, tensorboard=False,
                     on_phase=stop_at).train()
    resumed_trainer = NeoRLTrainer(config, tmp_path / "cut", progress=False, tensorboard=False)
    resumed = resumed_trainer.train()
    assert resumed.resumed_from_step == 170
    np.testing.assert_array_equal(resumed.rewards, full.rewards)
    np.testing.assert_array_equal(resumed.green, full.green)
    full_state = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)["agent"]
    for key, value in resumed_trainer.agent.state_dict().items():
        assert torch.equal(value, full_state[key]), key


def test_checkpoint_of_another_config_is_refused(tmp_path):
    NeoRLTrainer(_config(minutes=0.02), tmp_path, progress=False, tensorboard=False).train()
    other = NeoRLTrainer(_config(minutes=0.02, seed=4), tmp_path, progress=False,
                         tensorboard=False)
    with pytest.raises(ValueError, match="another config"):
        other.train()


def test_config_file_with_unknown_key_is_an_error_naming_it(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("name: x\nagent:\n  alpha: 0.1\n  alhpa: 0.2\n")
    with pytest.raises(ConfigError, match=re.escape("unknown key agent.alhpa")):
        load_train_config(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("runs: 0", "runs must be an integer >= 1, got runs=0"),
        ("agent: {alpha: 1.5}", "agent.alpha must be a number in (0, 1], got agent.alpha=1.5"),
        ("agent: {coupling: dense}", "agent.coupling must be one of ['per-map', 'all-maps']"),
        ("agent: {modalities: [pc, gps]}", "agent.modalities must be distinct names"),
        ("env: {world_size: -3}", "env: WaterWorldConfig.world_size must be a number in (0, 10000"),
        ("env: {size: 3}", "unknown key(s) env.size"),
        ("batch_seconds: 0.21", "batch_seconds must be a whole number of game steps"),
        ("minutes: fast", "minutes must be float, got 'fast'"),
        ("agent: {aversion_balance: 1}", "agent.aversion_balance must be bool, got 1"),
        ("agent: {resolution_weights: [1, 1]}",
         "agent.resolution_weights must be one number >= 0 per resolution (6 for resolutions="),
        ("agent: {resolutions: [5, 7], resolution_weights: [1, -1]}",
         "agent.resolution_weights must be one number >= 0 per resolution (2 for"),
        ("agent: {aversion_radius: 0}",
         "agent.aversion_radius must be a number in (0, inf), got agent.aversion_radius=0.0"),
    ],
)
def test_bad_config_values_are_errors_naming_the_key(tmp_path, text, message):
    path = tmp_path / "c.yaml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_train_config(path)


def test_shipped_training_config_loads():
    config = load_train_config("configs/pc-ovc.yaml")
    assert config.agent.modalities == ["pc", "ovc"] and config.total_steps == 15 * 60 * 50


def test_a_train_config_reads_boolean_agent_options(tmp_path):
    path = tmp_path / "bool.yaml"
    path.write_text("name: b\nagent: {aversion_balance: true}\n")
    assert load_train_config(path).agent.aversion_balance is True
    path.write_text("name: b\nagent: {aversion_balance: 1}\n")
    with pytest.raises(ConfigError, match=r"agent.aversion_balance must be bool, got 1"):
        load_train_config(path)


def test_recommended_config_is_the_quickstart_and_ablation_arm():
    # One recommended agent: the training config, the quickstart's arm, the ablation's and the
    # paper-scale study's arm must not drift apart.
    from neorl_torch.studies.spec import load_study

    agent = load_train_config("configs/neorl-recommended.yaml").agent
    assert agent.aversion_balance and agent.resolutions == [5, 7, 11, 13]
    assert (agent.step_size, agent.gamma, agent.exploration_bonus, agent.velocity_tiles) == (
        "count", 0.95, 0.1, 5)
    for study, arm in (("quickstart", "neoRL recommended"),
                       ("recommended-options", "neoRL recommended + maze options"),
                       ("paper-scale-recommended", "recommended")):
        spec = next(a for a in load_study(f"configs/{study}.yaml").arms if a.name == arm)
        assert from_dict(AgentConfig, spec.params["agent"], "agent") == agent, study
