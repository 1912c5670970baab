"""Issue 23, section 3: what can be checked before a study's first chunk is; faults end cleanly.

A bad ``--device``, a plain file where the study keeps a folder, ``--retries -1``, a second
study on the same ``--out``: exit 2 before anything runs, one line naming the flag or path. A
full disk: one message, the runs finished before it kept, no temporary file left. A damaged run
file is named as its run is done again.
"""

from __future__ import annotations

import errno
import fcntl
import os

import pytest

from neorl_torch import files
from neorl_torch.cli import main
from neorl_torch.studies.runner import LOCK_FILE

STUDY = ("name: s\nruns: 2\nminutes: 0.05\nseed: 3\nsave_agents: true\narms:\n"
         "  - {name: lq, kind: linear-q}\n  - {name: rnd, kind: random}\n")


@pytest.fixture
def config(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(STUDY)
    return path


def _study(capsys, config, out, *flags):
    capsys.readouterr()
    code = main(["study", str(config), "--out", str(out), "--workers", "1", "--no-progress",
                 *flags])
    return code, capsys.readouterr().err


def _one_line(code, err, *expected):
    assert code == 2, (code, err)
    assert "Traceback" not in err and err.count("\n") == 1, err
    for text in expected:
        assert text in err, err


@pytest.mark.parametrize("device, expected", [
    ("nonsense", "--device must be 'cpu' or a CUDA device"),
    ("cuda:99", "--device cuda:99: this machine has"),
])
def test_a_bad_device_is_refused_before_the_first_chunk(capsys, config, tmp_path, device,
                                                        expected):
    out = tmp_path / "out"
    _one_line(*_study(capsys, config, out, "--device", device), expected)
    assert not (out / "runs").exists()


@pytest.mark.parametrize("folder", ["tb", "runs", "work", "agents", "tb/lq", "runs/rnd"])
def test_a_plain_file_where_a_folder_goes_is_refused_before_the_first_chunk(capsys, config,
                                                                            tmp_path, folder):
    out = tmp_path / "out"
    (out / folder).parent.mkdir(parents=True, exist_ok=True)
    (out / folder).write_text("in the way")
    _one_line(*_study(capsys, config, out), f"{out / folder} is a file", "move it away")


def test_retries_below_zero_are_refused_without_ray(capsys, config, tmp_path):
    _one_line(*_study(capsys, config, tmp_path / "out", "--retries", "-1"),
              "--retries must be an integer >= 0, got --retries -1")


def test_a_second_study_on_the_same_out_is_refused(capsys, config, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with open(out / LOCK_FILE, "a+") as held:  # the first study holds the lock
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("4242")
        held.flush()
        _one_line(*_study(capsys, config, out), "another neorl-torch study (process 4242)",
                  "use another --out")
    assert _study(capsys, config, out)[0] == 0  # released: the study runs


def test_a_full_disk_gives_one_message_keeps_finished_runs_and_no_temp_files(
        capsys, config, tmp_path, monkeypatch):
    out = tmp_path / "out"
    real_fsync, calls = os.fsync, []

    def fsync(fd):  # the disk fills up at the third file: study.json, run 0, then run 1
        calls.append(fd)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    code, err = _study(capsys, config, out)
    _one_line(code, err, f"{out / 'runs' / 'lq' / 'run_0001.npz'}: No space left on device",
              "free some space")
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]
    assert (out / "runs" / "lq" / "run_0000.npz").is_file()  # finished before: kept
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert _study(capsys, config, out)[0] == 0
    assert sorted(p.name for p in (out / "runs" / "lq").iterdir()) == ["run_0000.npz",
                                                                       "run_0001.npz"]


def test_a_damaged_run_file_is_named_as_its_run_is_redone(capsys, config, tmp_path):
    out = tmp_path / "out"
    assert _study(capsys, config, out)[0] == 0
    run = out / "runs" / "lq" / "run_0001.npz"
    run.write_bytes(run.read_bytes()[:100])
    code, err = _study(capsys, config, out)
    assert code == 0
    assert f"{run} is damaged or from another config: run 1 of arm 'lq' is done again" in err


def test_write_atomically_names_the_file_and_leaves_no_temp_file(tmp_path, monkeypatch):
    def fsync(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", fsync)
    with pytest.raises(OSError, match="No space left") as caught:
        files.write_atomically(tmp_path / "a.txt", b"x")
    assert caught.value.filename == str(tmp_path / "a.txt")
    assert os.listdir(tmp_path) == []
