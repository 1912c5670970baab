"""Issue 11, defects 3, 4 and 6 and the study's weak answers: every bad input is one line naming
it, with exit 2, before any chunk runs; output folders that cannot be written are named."""

from __future__ import annotations

import errno
import json

import pytest

from neorl_torch.cli import main
from neorl_torch.studies import runner as study_module
from neorl_torch.studies import runs as run_files

ARM = "{name: A, kind: random}"
GOOD = f"name: s\nruns: 1\nminutes: 0.05\narms:\n  - {ARM}\n"


def _cli(capsys, argv: list[str], code: int = 2) -> str:
    capsys.readouterr()
    assert main(argv) == code
    err = capsys.readouterr().err
    if code == 2:
        assert "Traceback" not in err and err.count("\n") == 1, err
    return err


@pytest.fixture
def done(tmp_path, capsys):
    """A finished one-arm study folder."""
    config = tmp_path / "s.yaml"
    config.write_text(GOOD)
    out = tmp_path / "out"
    _cli(capsys, ["study", str(config), "--out", str(out), "--workers", "1", "--no-progress"], 0)
    return config, out


BAD_STUDIES = {
    "arm named 123": ("name: s\narms:\n  - {name: 123, kind: random}\n",
                      "arms[0].name must be non-empty text (quote a number in YAML), got 123"),
    "description 5": (f"name: s\ndescription: 5\narms: [{ARM}]\n",
                      "description must be text (quote it in YAML), got description=5"),
    "arm runs true": ("name: s\narms: [{name: A, kind: random, runs: true}]\n",
                      "arm 'A': runs must be an integer >= 1 (or 0 for the study's), got "
                      "runs=True"),
    "arm minutes nan": ("name: s\narms: [{name: A, kind: random, minutes: .nan}]\n",
                        "arm 'A': minutes must be a number > 0 (finite; 0 for the study's), got "
                        "minutes=nan"),
    "arm minutes inf": ("name: s\narms: [{name: A, kind: random, minutes: .inf}]\n",
                        "got minutes=inf"),
    "kind a list": ("name: s\narms: [{name: A, kind: [random]}]\n",
                    "arm 'A': kind must be one of ['chase', 'dqn', 'linear-q', 'neorl', 'ppo', "
                    "'random'], got ['random']"),
    "arm named .": ("name: s\narms: [{name: ., kind: random}]\n",
                    "arms[0].name '.' cannot name a folder"),
    "arm named ..": ("name: s\narms: [{name: '..', kind: random}]\n",
                     "arms[0].name '..' cannot name a folder"),
    "steps_per_second 7": (f"name: s\nenv: {{steps_per_second: 7}}\narms: [{ARM}]\n",
                           "env: "),
    "env a list": (f"name: s\nenv: [1]\narms: [{ARM}]\n", "env must be a mapping"),
    "arms a string": ("name: s\narms: random\n", "arms must be a non-empty list of arms"),
    "study named ..": (f"name: '..'\narms: [{ARM}]\n", "name must be letters"),
    "save_replay alone": (f"name: s\nsave_replay: true\narms: [{ARM}]\n",
                          "save_replay: true keeps DQN replays in the saved agents and needs "
                          "save_agents: true"),
    "save_replay 1": (f"name: s\nsave_agents: true\nsave_replay: 1\narms: [{ARM}]\n",
                      "save_replay must be true or false, got 1"),
}


@pytest.mark.parametrize("case", list(BAD_STUDIES))
def test_a_bad_study_is_refused_in_one_line_before_anything_runs(tmp_path, capsys, case):
    text, message = BAD_STUDIES[case]
    config = tmp_path / "s.yaml"
    config.write_text(text)
    err = _cli(capsys, ["study", str(config), "--out", str(tmp_path / "out")])
    assert f"{config}: " in err and message in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv", [["--workers", "0"], ["--workers", "-3"], ["--runs", "0"],
                                  ["--minutes", "nan"], ["--minutes", "-1"]])
def test_bad_command_line_numbers_are_refused(tmp_path, capsys, argv):
    config = tmp_path / "s.yaml"
    config.write_text(GOOD)
    err = _cli(capsys, ["study", str(config), "--out", str(tmp_path / "out"), *argv])
    assert argv[0].lstrip("-") in err


@pytest.mark.parametrize("content", ["{not json", "", "[]", "\"text\""])
def test_a_damaged_study_json_is_named_by_study_and_plot(done, capsys, content):
    config, out = done
    (out / "study.json").write_text(content)
    for argv in (["study", str(config), "--out", str(out)], ["plot", str(out)]):
        err = _cli(capsys, argv)
        assert str(out / "study.json") in err


def test_an_edited_study_json_is_refused_by_plot(done, capsys):
    _, out = done
    data = json.loads((out / "study.json").read_text())
    (out / "study.json").write_text(json.dumps({**data, "colour": "red"}))
    assert "unknown key colour" in _cli(capsys, ["plot", str(out)])
    (out / "study.json").write_text(json.dumps({**data, "description": 5}))
    assert "description must be text" in _cli(capsys, ["plot", str(out)])


def test_plot_says_why_no_run_matches_and_keeps_the_summary(done, capsys):
    _, out = done
    summary = (out / "summary.md").read_text()
    data = json.loads((out / "study.json").read_text())
    data["seed"] = 99  # the runs on disk are another seed's
    for arm in data["arms"]:
        arm["minutes"] = data["minutes"]
    (out / "study.json").write_text(json.dumps(data))
    err = _cli(capsys, ["plot", str(out)])
    assert "no finished run" in err and "written for another config of the arm" in err
    assert (out / "summary.md").read_text() == summary


def test_a_directory_where_a_run_file_belongs_is_named_and_no_tmp_is_left(tmp_path, capsys):
    config = tmp_path / "s.yaml"
    config.write_text(GOOD)
    out = tmp_path / "out"
    (out / "runs" / "A" / "run_0000.npz").mkdir(parents=True)
    err = _cli(capsys, ["study", str(config), "--out", str(out), "--workers", "1",
                        "--no-progress"])
    assert f"{out / 'runs' / 'A' / 'run_0000.npz'} is not a file" in err
    assert not list((out / "runs" / "A").glob(".*tmp*"))


def test_out_that_is_a_file_is_named(tmp_path, capsys):
    config = tmp_path / "s.yaml"
    config.write_text(GOOD)
    (tmp_path / "out").write_text("a file")
    assert "is a file" in _cli(capsys, ["study", str(config), "--out", str(tmp_path / "out")])


@pytest.mark.parametrize(("code", "cause"), [(errno.EACCES, "Permission denied"),
                                             (errno.ENOSPC, "No space left on device")])
def test_an_unwritable_output_folder_is_one_line_naming_path_and_cause(tmp_path, capsys,
                                                                      monkeypatch, code, cause):
    config = tmp_path / "s.yaml"
    config.write_text(GOOD)
    target = tmp_path / "out" / "runs" / "A" / "run_0000.npz"

    def refuse(path, *args, **kwargs):
        raise OSError(code, cause, str(target))

    monkeypatch.setattr(study_module, "write_run", refuse)
    err = _cli(capsys, ["study", str(config), "--out", str(tmp_path / "out"), "--workers", "1",
                        "--no-progress"])
    assert f"{target}: {cause}" in err


def test_write_run_leaves_no_tmp_when_it_fails(tmp_path):
    target = tmp_path / "run_0000.npz"
    target.mkdir()
    with pytest.raises(OSError) as caught:
        run_files.write_run(target, [0.0], {"version": 1})
    assert caught.value.filename == str(target)
    assert [p.name for p in tmp_path.iterdir()] == ["run_0000.npz"]


def test_a_study_json_older_than_newer_fields_reads_with_their_defaults(done, capsys):
    """A study.json written before fields existed (study, world and arm fields left out) is
    plotted and resumed with their defaults; an edited value in it is still refused."""
    config, out = done
    data = json.loads((out / "study.json").read_text())
    old = {k: v for k, v in data.items() if k not in ("save_agents", "save_replay", "logger")}
    old["env"] = {k: v for k, v in data["env"].items() if k != sorted(data["env"])[-1]}
    old["arms"] = [{k: v for k, v in arm.items() if k not in ("grid_of", "grid_point")}
                   for arm in data["arms"]]
    assert len(json.dumps(old)) < len(json.dumps(data))
    (out / "study.json").write_text(json.dumps(old))
    _cli(capsys, ["plot", str(out)], 0)
    _cli(capsys, ["study", str(config), "--out", str(out), "--workers", "1", "--no-progress"], 0)
    assert json.loads((out / "study.json").read_text()) == old  # kept as it was written
    old["arms"][0]["runs"] = 0  # resolves to the study's runs: an edit, not a default
    (out / "study.json").write_text(json.dumps(old))
    err = _cli(capsys, ["plot", str(out)])
    assert "was edited" in err and "runs: 0 -> 1" in err


WORK_STUDY = ("name: w\nruns: 2\nminutes: 0.05\nchunk_runs: 1\n"
              "arms:\n  - {name: A, kind: neorl, params: {agent: {resolutions: [1, 3]}}}\n")


def test_work_is_removed_once_every_run_is_written_unless_kept(tmp_path, capsys):
    import numpy as np

    config = tmp_path / "w.yaml"
    config.write_text(WORK_STUDY)
    out = tmp_path / "out"
    argv = ["study", str(config), "--out", str(out), "--workers", "1", "--no-progress"]
    _cli(capsys, [*argv, "--keep-work"], 0)
    checkpoints = sorted(p.relative_to(out).as_posix() for p in out.rglob("checkpoint.pt"))
    assert checkpoints == ["work/A/0000-0000/checkpoint.pt", "work/A/0001-0001/checkpoint.pt"]
    first = np.load(out / "runs" / "A" / "run_0001.npz")["rewards"]
    # A run missing: kept while it is (the chunk resumes from its checkpoint), removed after.
    (out / "runs" / "A" / "run_0001.npz").unlink()
    study = study_module.load_study(config)
    study_module._remove_work(study, out, 1, None)
    assert (out / "work" / "A" / "0001-0001" / "checkpoint.pt").is_file()
    (out / "work" / "A" / "0000-0000" / "checkpoint.pt.damaged").write_bytes(b"set aside")
    capsys.readouterr()
    assert main(argv) == 0
    said = capsys.readouterr().out
    assert "removed the chunk checkpoints" in said and "kept 1 damaged" in said
    assert np.array_equal(np.load(out / "runs" / "A" / "run_0001.npz")["rewards"], first)
    assert [p.name for p in (out / "work").rglob("*") if p.is_file()] == [
        "checkpoint.pt.damaged"]
    assert main(argv) == 0 and not list((out / "work").rglob("checkpoint.pt"))
