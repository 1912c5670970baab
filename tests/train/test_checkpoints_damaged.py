"""Damaged checkpoints: each is named; ``train`` says that ``--fresh`` starts
over, and a study sets a damaged chunk checkpoint aside and redoes its runs (else every rerun
failed on it the same way)."""

from __future__ import annotations

import hashlib
import os
import shutil

import numpy as np
import pytest

from neorl_torch.cli import main
from neorl_torch.config import CheckpointError
from neorl_torch.train.trainer import read_checkpoint_file

TRAIN = "name: t\nruns: 1\nminutes: 0.05\nagent: {modalities: [pc], resolutions: [4, 8]}\n"
STUDY = ("name: s\nruns: 2\nminutes: 0.05\nseed: 3\narms:\n"
         "  - {name: A, kind: neorl, params: {agent: {modalities: [pc], resolutions: [4, 8]}}}\n")


def _damage(path, how: str) -> None:
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "garbage":
        path.write_bytes(os.urandom(len(data)))
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "one byte flipped":
        i = len(data) - 100
        path.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1 :])
    elif how == "a text file":
        path.write_text("not a checkpoint\n")


HOW = ["truncated", "garbage", "empty", "one byte flipped", "a text file"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("train")
    config = folder / "t.yaml"
    config.write_text(TRAIN)
    out = folder / "out"
    assert main(["train", "--config", str(config), "--out", str(out), "--no-progress"]) == 0
    return config, out


@pytest.mark.parametrize("how", HOW)
def test_train_names_a_damaged_checkpoint_and_fresh_starts_over(trained, tmp_path, capsys, how):
    config, first = trained
    out = tmp_path / "out"
    out.mkdir()
    for name in ("checkpoint.pt", "checkpoint.pt.sha256"):
        shutil.copy(first / name, out / name)
    _damage(out / "checkpoint.pt", how)
    capsys.readouterr()
    assert main(["train", "--config", str(config), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert f"checkpoint {out / 'checkpoint.pt'} is damaged" in err and "--fresh starts over" in err
    assert main(["train", "--config", str(config), "--out", str(out), "--no-progress",
                 "--fresh"]) == 0
    again = np.load(out / "rewards.npz")["rewards"]
    np.testing.assert_array_equal(again, np.load(first / "rewards.npz")["rewards"])


def test_checkpoints_carry_a_checksum_and_old_files_still_load(trained, tmp_path):
    _, out = trained
    raw = (out / "checkpoint.pt").read_bytes()
    assert (out / "checkpoint.pt.sha256").read_text() == hashlib.sha256(raw).hexdigest()
    state = read_checkpoint_file(out / "checkpoint.pt")
    old = tmp_path / "old.pt"
    old.write_bytes(raw)  # a file from before the checksum files: read unchecked
    assert read_checkpoint_file(old)["step"] == state["step"]
    with pytest.raises(CheckpointError, match="cannot be read"):
        read_checkpoint_file(tmp_path)


@pytest.mark.parametrize("how", ["truncated", "one byte flipped"])
def test_a_study_sets_a_damaged_chunk_checkpoint_aside_and_redoes_its_runs(tmp_path, capsys,
                                                                           trained, how):
    config = tmp_path / "s.yaml"
    config.write_text(STUDY)
    clean, damaged = tmp_path / "clean", tmp_path / "damaged"
    assert main(["study", str(config), "--out", str(clean), "--workers", "1",
                 "--no-progress", "--keep-work"]) == 0
    # A chunk checkpoint left half-written (or overwritten) by a crash: the study must not fail
    # on it at every rerun.
    chunk = damaged / "work" / "A" / "0000-0001"
    chunk.mkdir(parents=True)
    for name in ("checkpoint.pt", "checkpoint.pt.sha256"):
        shutil.copy(clean / "work" / "A" / "0000-0001" / name, chunk / name)
    _damage(chunk / "checkpoint.pt", how)
    capsys.readouterr()
    assert main(["study", str(config), "--out", str(damaged), "--workers", "1",
                 "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert f"checkpoint {chunk / 'checkpoint.pt'} is damaged" in err and "start over" in err
    assert (chunk / "checkpoint.pt.damaged").exists()
    for run in ("run_0000.npz", "run_0001.npz"):
        a, b = np.load(clean / "runs" / "A" / run), np.load(damaged / "runs" / "A" / run)
        np.testing.assert_array_equal(a["rewards"], b["rewards"])
