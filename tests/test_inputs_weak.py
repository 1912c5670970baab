"""Issue 23, section 3: YAML nesting and alias bombs, exponent floats, devices and other files.

Each case is one of the issue's reproductions, or its "weak" list: a clear message (one line,
naming the file or flag, the value cut short) instead of a traceback, a 351 MB message or advice
that does not fit.
"""

from __future__ import annotations

import os
import time

import pytest

from neorl_torch.cli import main
from neorl_torch.config import ConfigError, read_yaml, require_device, shown
from neorl_torch.envs.maze_encoder import load_encoder


def _refused(capsys, argv, *expected):
    capsys.readouterr()
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and err.count("\n") == 1, (code, err)
    for text in expected:
        assert text in err, err
    return err


def _bomb(levels: int = 30) -> str:
    lines = ["name: s", "a0: &a0 [1.0, 1.0]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, levels)]
    lines.append(f"arms: [{{name: A, kind: neorl, params: {{agent: {{desire: *a{levels - 1}}}}}}}]")
    return "\n".join(lines) + "\n"


def test_a_yaml_alias_bomb_is_refused_quickly_in_one_short_line(tmp_path, capsys):
    path = tmp_path / "bomb.yaml"
    path.write_text(_bomb())
    start = time.perf_counter()
    err = _refused(capsys, ["study", path], "more than 100,000 values", "aliases")
    assert time.perf_counter() - start < 10 and len(err) < 300


@pytest.mark.parametrize("depth", [60, 4000])
def test_a_deeply_nested_yaml_is_refused(tmp_path, capsys, depth):
    path = tmp_path / "deep.yaml"
    path.write_text("name: s\nx: " + "[" * depth + "]" * depth + "\n")
    _refused(capsys, ["study", path], str(path), "nests more than 50 levels")


def test_a_small_alias_is_still_read(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text("base: &b {alpha: 0.1}\nagent: *b\n")
    assert read_yaml(path)["agent"] == {"alpha": 0.1}


@pytest.mark.parametrize("text, value", [("1e30", 1e30), ("1e-9", 1e-9), ("-2E+3", -2000.0),
                                         ("1_0e2", 1000.0), ("1.5e3", 1500.0), ("10", 10)])
def test_exponent_floats_read_as_numbers(tmp_path, text, value):
    path = tmp_path / "f.yaml"
    path.write_text(f"x: {text}\n")
    read = read_yaml(path)["x"]
    assert read == value and type(read) is type(value)


def test_an_exponent_minutes_is_taken_by_a_train_config(tmp_path):
    from neorl_torch.train.config import load_train_config

    path = tmp_path / "t.yaml"
    path.write_text("minutes: 5e-1\nagent: {alpha: 5e-2}\n")
    config = load_train_config(path)
    assert config.minutes == 0.5 and config.agent.alpha == 0.05


def test_a_huge_value_is_cut_short_in_messages():
    text = shown(list(range(10**6)))
    assert len(text) < 100 and text.endswith("...]")
    assert len(shown("x" * 10**6)) < 80


def test_dev_null_as_a_config_is_named_as_not_a_regular_file(capsys):
    _refused(capsys, ["study", os.devnull], "is not a regular file")


def test_an_agent_file_linked_to_dev_zero_is_named_as_not_a_regular_file(tmp_path, capsys):
    link = tmp_path / "run_0000.pt"
    link.symlink_to("/dev/zero")
    _refused(capsys, ["eval", link], "is not a regular file")


def test_train_minutes_inf_is_refused_by_its_stated_range(tmp_path, capsys):
    path = tmp_path / "t.yaml"
    path.write_text("runs: 1\n")
    err = _refused(capsys, ["train", "--config", path, "--minutes", "inf"], "minutes")
    assert "(0, 1e+06]" in err and "got --minutes inf" in err


def test_train_out_a_file_says_so(tmp_path, capsys):
    path = tmp_path / "t.yaml"
    path.write_text("runs: 1\nminutes: 0.05\n")
    (tmp_path / "f").write_text("x")
    _refused(capsys, ["train", "--config", path, "--out", tmp_path / "f"],
             f"--out {tmp_path / 'f'} is a file")


@pytest.mark.parametrize("device", ["nonsense", "cuda:99", "cpu:0", ""])
def test_require_device_refuses_what_this_machine_lacks(device):
    with pytest.raises(ConfigError, match="--device"):
        require_device("--device", device)


def test_train_device_is_checked(tmp_path, capsys):
    path = tmp_path / "t.yaml"
    path.write_text("runs: 1\nminutes: 0.05\n")
    _refused(capsys, ["train", "--config", path, "--device", "cuda:99"], "--device cuda:99")


@pytest.mark.parametrize("content", [b"", b"garbage", None])
def test_load_encoder_names_a_bad_file(tmp_path, content):
    import torch

    path = tmp_path / "enc.pt"
    if content is None:
        torch.save({"format_version": 1}, path)  # no config, no weights
    else:
        path.write_bytes(content)
    with pytest.raises(ValueError, match="encoder file") as caught:
        load_encoder(path)
    assert "EOFError" not in type(caught.value).__name__


def test_human_render_without_pygame_names_this_package_extra(monkeypatch):
    import builtins

    import gymnasium as gym
    from gymnasium.error import DependencyNotInstalled

    real = builtins.__import__

    def no_pygame(name, *args, **kwargs):
        if name == "pygame":
            raise ImportError("no pygame")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pygame)
    with pytest.raises(DependencyNotInstalled, match=r"neorl-torch\[render\]"):
        gym.make("neorl_torch/WaterWorld-v0", render_mode="human")


# ---------------------------------------------------------------------- H5a's own pass
@pytest.mark.parametrize("minutes", ["0.051", "1e-9", "0.001"])
def test_study_minutes_must_be_whole_reward_bins(tmp_path, capsys, minutes):
    """A run of 0.051 game minutes ended in a traceback: 16 bins returned, 15 expected."""
    path = tmp_path / "s.yaml"
    path.write_text(f"name: s\nruns: 1\nminutes: {minutes}\narms: [{{name: A, kind: random}}]\n")
    _refused(capsys, ["study", path, "--out", tmp_path / "o"], "whole number of 0.2 s reward bins")


def test_a_checkpoint_linked_to_dev_zero_is_refused_unread(tmp_path, capsys):
    """Reading it filled the memory."""
    path = tmp_path / "t.yaml"
    path.write_text("runs: 1\nminutes: 0.05\nagent: {modalities: [pc], resolutions: [2]}\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "checkpoint.pt").symlink_to("/dev/zero")
    _refused(capsys, ["train", "--config", path, "--out", out, "--no-progress"],
             "not a regular file")


@pytest.mark.parametrize("flags, expected", [(["--runs", "0"], "--runs must be an integer >= 1"),
                                             (["--seed", "-1"], "--seed must be"),
                                             (["--minutes", "nan"], "--minutes must be")])
def test_train_and_study_overrides_are_named_as_flags(tmp_path, capsys, flags, expected):
    path = tmp_path / "t.yaml"
    path.write_text("runs: 1\nminutes: 0.05\n")
    _refused(capsys, ["train", "--config", path, *flags], expected)
    if flags[0] != "--seed":
        _refused(capsys, ["study", "quickstart", "--out", tmp_path / "o", *flags], expected)
