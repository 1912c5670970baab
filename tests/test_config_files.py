"""Config files that are not what they should be (binary, duplicate keys, empty, malformed) give
one clear line naming the file and exit 2."""

from __future__ import annotations

import re

import pytest

from neorl_torch.cli import main
from neorl_torch.config import ConfigError, read_yaml

STUDY = "name: s\nruns: 1\nminutes: 0.1\narms:\n  - {name: A, kind: random}\n"
TRAIN = "name: t\nruns: 1\nminutes: 0.1\n"


def _one_line_exit_2(capsys, argv: list[str], *expected: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    for text in expected:
        assert text in err, (text, err)
    return err


BROKEN = {
    "unclosed bracket": ("name: s\narms: [{name: A, kind: random}\n", "line 3, column 1"),
    "tab indentation": ("name: s\narms:\n\t- {name: A, kind: random}\n", "line 3, column 1"),
    "duplicate key": (STUDY + "runs: 2\n", "line 6, column 1: invalid YAML: duplicate key 'runs'"),
    "duplicate arm key": ("name: s\narms:\n  - {name: A, kind: random, name: B}\n",
                          "duplicate key 'name'"),
    "empty": ("", "is empty"),
    "only a comment": ("# nothing here\n", "is empty"),
    "a list": ("- name: s\n", "must hold a mapping of keys, got a list"),
}


@pytest.mark.parametrize("case", list(BROKEN))
@pytest.mark.parametrize("command", ["study", "train"])
def test_a_broken_config_file_is_one_line_naming_file_line_and_column(tmp_path, capsys, case,
                                                                      command):
    text, expected = BROKEN[case]
    path = tmp_path / "c.yaml"
    path.write_text(text)
    argv = ["study", str(path), "--out", str(tmp_path / "out")] if command == "study" else \
        ["train", "--config", str(path), "--out", str(tmp_path / "out")]
    _one_line_exit_2(capsys, argv, str(path), expected)
    assert not (tmp_path / "out").exists()  # nothing ran, nothing was written


@pytest.mark.parametrize("content", [b"\x89PNG\r\n\x1a\n\x00\x00\x00", b"name: s\x00\x01\x02"])
def test_a_binary_file_is_not_a_config(tmp_path, capsys, content):
    path = tmp_path / "c.yaml"
    path.write_bytes(content)
    _one_line_exit_2(capsys, ["study", str(path)], str(path), "a config is a YAML text file")


def test_a_directory_or_a_missing_file_is_not_a_config(tmp_path, capsys):
    _one_line_exit_2(capsys, ["study", str(tmp_path)], "is a directory")
    _one_line_exit_2(capsys, ["train", "--config", str(tmp_path / "nope.yaml")], "does not exist")


def test_anchors_and_merge_keys_still_work(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("base: &b {x: 1, y: 2}\nc:\n  <<: *b\n  y: 3\n")
    assert read_yaml(path) == {"base": {"x": 1, "y": 2}, "c": {"x": 1, "y": 3}}


def test_read_yaml_errors_are_config_errors(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("a: 1\na: 2\n")
    with pytest.raises(ConfigError, match=re.escape(f"{path}, line 2, column 1")):
        read_yaml(path)


@pytest.mark.parametrize(
    ("text", "argv", "message"),
    [
        (TRAIN + "env: {steps_per_second: 7}\n", [],
         "batch_seconds must be a whole number of game steps (1 / 7 s each)"),
        ("name: t\nruns: true\n", [], "runs must be int, got True"),
        ("name: t\nminutes: .nan\n", [], "minutes must be a number in (0, 1e+06], got "
                                          "minutes=nan"),
        # Flags are named as flags (issue 23), not as the config's keys:
        (TRAIN, ["--runs", "0"], "--runs must be an integer >= 1, got --runs=0"),
        (TRAIN, ["--minutes", "inf"],
         "--minutes must be a number in (0, 1e+06], got --minutes inf"),
        ("name: t\nagent: {seed: 1}\n", [], "unknown key agent.seed"),
    ],
)
def test_train_config_errors_name_the_file(tmp_path, capsys, text, argv, message):
    path = tmp_path / "t.yaml"
    path.write_text(text)
    _one_line_exit_2(capsys, ["train", "--config", str(path), "--out", str(tmp_path / "o"),
                              *argv], *([] if argv else [f"{path}: "]), message)
