"""Issue 23, section 2: checkpoints are read with ``torch.load(..., weights_only=True)`` only.

A checkpoint whose unpickling would run code (the issue's PWNED file: a ``torch.save`` of an
object whose ``__reduce__`` creates a file, with its ``.sha256`` rewritten to match) is refused
before any of it runs, by ``train`` and by a resuming ``study``, with exit 2 and what to do; a
plain checkpoint whose contents do not fit the setup (shapes, dtypes, NaN, steps) is refused
naming the part.
"""

from __future__ import annotations

import hashlib
import io
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from neorl_torch.cli import main
from neorl_torch.config import CheckpointError
from neorl_torch.train.checkpoint import (
    NDARRAY_TAG,
    PickledCheckpointError,
    from_plain,
    read_checkpoint_file,
    to_plain,
    write_checkpoint_file,
)

TRAIN = "name: t\nruns: 1\nminutes: 0.05\nagent: {modalities: [pc], resolutions: [4, 8]}\n"
STUDY = ("name: s\nruns: 1\nminutes: 0.05\nseed: 3\narms:\n"
         "  - {name: neo, kind: neorl, params: {agent: {modalities: [pc], resolutions: [4]}}}\n")


class _Touch:
    """Unpickling this runs ``open(path, "w")``: the issue's ``touch PWNED``."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _plant(checkpoint: Path, payload: object) -> None:
    """Replace a checkpoint by a torch.save of ``payload``, its checksum rewritten to match."""
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    checkpoint.write_bytes(buffer.getvalue())
    checkpoint.with_name(checkpoint.name + ".sha256").write_text(
        hashlib.sha256(buffer.getvalue()).hexdigest())


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("train")
    config = folder / "t.yaml"
    config.write_text(TRAIN)
    out = folder / "out"
    assert main(["train", "--config", str(config), "--out", str(out), "--no-progress"]) == 0
    return config, out


def test_the_pwned_checkpoint_is_refused_by_train_before_it_runs(trained, tmp_path, capsys):
    config, first = trained
    out = tmp_path / "d"
    shutil.copytree(first, out)
    pwned = tmp_path / "PWNED"
    _plant(out / "checkpoint.pt", {"version": 2, "x": _Touch(pwned)})
    capsys.readouterr()
    code = main(["train", "--config", str(config), "--out", str(out), "--no-progress",
                 "--minutes", "0.1"])
    err = capsys.readouterr().err
    assert not pwned.exists(), "the checkpoint's code ran"
    assert code == 2 and "Traceback" not in err and err.count("\n") == 1, err
    assert f"checkpoint {out / 'checkpoint.pt'} holds pickled Python objects" in err
    assert "--fresh" in err and "weights_only=False" not in err, err
    # --fresh starts over without reading it.
    assert main(["train", "--config", str(config), "--out", str(out), "--no-progress",
                 "--fresh"]) == 0
    assert not pwned.exists()


def test_the_pwned_checkpoint_is_refused_by_a_resuming_study(tmp_path, capsys):
    config = tmp_path / "s.yaml"
    config.write_text(STUDY)
    out = tmp_path / "out"
    assert main(["study", str(config), "--out", str(out), "--workers", "1", "--no-progress",
                 "--keep-work"]) == 0
    chunk = out / "work" / "neo" / "0000-0000"
    assert (chunk / "checkpoint.pt").is_file()
    (out / "runs" / "neo" / "run_0000.npz").unlink()  # so the study resumes that chunk
    pwned = tmp_path / "PWNED"
    _plant(chunk / "checkpoint.pt", {"version": 2, "x": _Touch(pwned)})
    capsys.readouterr()
    code = main(["study", str(config), "--out", str(out), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert not pwned.exists(), "the checkpoint's code ran"
    assert code == 2 and "Traceback" not in err, err
    assert "holds pickled Python objects" in err and f"delete {chunk}" in err, err
    assert not (out / "runs" / "neo" / "run_0000.npz").exists()  # nothing started
    shutil.rmtree(chunk)
    assert main(["study", str(config), "--out", str(out), "--workers", "1",
                 "--no-progress"]) == 0


def test_an_old_pickled_checkpoint_is_refused_with_what_to_do(trained, tmp_path):
    _, first = trained
    state = torch.load(first / "checkpoint.pt", weights_only=True)
    old = from_plain(state)  # version 1 held numpy arrays pickled as such
    old["version"] = 1
    path = tmp_path / "checkpoint.pt"
    _plant(path, old)
    with pytest.raises(PickledCheckpointError, match="numpy") as caught:
        read_checkpoint_file(path)
    assert "delete it, or rerun with --fresh" in str(caught.value)


def test_numpy_arrays_round_trip_bit_for_bit_as_plain_tensors(tmp_path):
    rng = np.random.default_rng(5)
    state = {"version": 2, "a": rng.normal(size=(3, 4)), "b": np.arange(6, dtype=np.int64)[::2],
             "rng": rng.bit_generator.state, "flag": np.bool_(True), "n": np.int64(7),
             "nested": [{"c": np.zeros((0, 2), dtype=np.float32)}], "t": torch.ones(2)}
    path = tmp_path / "c.pt"
    write_checkpoint_file(path, state)
    raw = torch.load(path, weights_only=True)
    assert set(raw["a"]) == {NDARRAY_TAG} and torch.is_tensor(raw["a"][NDARRAY_TAG])
    back = read_checkpoint_file(path)
    assert back["a"].dtype == np.float64 and np.array_equal(back["a"], state["a"])
    assert back["b"].tolist() == [0, 2, 4] and back["b"].dtype == np.int64
    assert back["rng"] == state["rng"] and back["flag"] is True and back["n"] == 7
    assert back["nested"][0]["c"].shape == (0, 2) and torch.equal(back["t"], state["t"])
    assert to_plain(back)["a"][NDARRAY_TAG].dtype == torch.float64


def _edited(first: Path, tmp_path: Path, edit) -> Path:
    out = tmp_path / "d"
    shutil.copytree(first, out)
    state = read_checkpoint_file(out / "checkpoint.pt")
    edit(state)
    write_checkpoint_file(out / "checkpoint.pt", state)
    return out


EDITS = {
    "agent weights NaN": (lambda s: s["agent"]["layers.pc.weights"].fill_(float("nan")),
                          "agent.layers.pc.weights holds NaN"),
    "agent weights of another shape": (
        lambda s: s["agent"].__setitem__("layers.pc.weights", torch.zeros(1, 3)),
        "agent.layers.pc.weights is torch.float32 [1, 3]"),
    "agent weights float64": (
        lambda s: s["agent"].__setitem__("layers.pc.weights",
                                         s["agent"]["layers.pc.weights"].double()),
        "torch.float64"),
    "an unknown agent tensor": (lambda s: s["agent"].__setitem__("x", torch.zeros(1)),
                                "agent holds"),
    "world bodies of another shape": (
        lambda s: s["world"].__setitem__("bodies", np.zeros((1, 9, 4))), "world.bodies"),
    "world bodies infinite": (lambda s: s["world"]["bodies"].fill(np.inf), "NaN or infinite"),
    "a random stream of another generator": (
        lambda s: s["world"]["rng"][0].__setitem__("bit_generator", "PCG64DXSM"),
        "world cannot be restored"),
    "a random stream missing": (lambda s: s["world"].__setitem__("rng", []), "world.rng"),
    "step negative": (lambda s: s.__setitem__("step", -10), "step -10"),
    "step beyond the run": (lambda s: s.__setitem__("step", 10**9), "step 1000000000"),
    "step not a number": (lambda s: s.__setitem__("step", "x"), "step 'x'"),
    "bins that do not make the step": (
        lambda s: s["binner"].__setitem__("bins", np.zeros((1, 1))), "reward bins"),
    "catches of another dtype": (lambda s: s.__setitem__("green", s["green"].astype(float)),
                                 "green is float64"),
    "a key missing": (lambda s: s.pop("binner"), "its state holds"),
    # found by tests/fuzz/test_fuzz_inputs.py (a ValueError traceback: an array compared):
    "config an array": (lambda s: s.__setitem__("config", np.zeros(3)), "another config"),
    "run_ids an array": (lambda s: s.__setitem__("run_ids", np.zeros(1, dtype=np.int64)),
                         "another config"),
}


@pytest.mark.parametrize("edit", list(EDITS))
def test_a_plain_checkpoint_that_does_not_fit_is_refused_naming_the_part(trained, tmp_path,
                                                                        capsys, edit):
    config, first = trained
    change, expected = EDITS[edit]

    def halfway(state):  # a checkpoint from the middle of a longer run
        change(state)

    out = _edited(first, tmp_path, halfway)
    capsys.readouterr()
    code = main(["train", "--config", str(config), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and err.count("\n") == 1, err
    assert f"checkpoint {out / 'checkpoint.pt'}" in err and expected in err, err


def test_a_checkpoint_with_another_format_version_is_refused(trained, tmp_path):
    _, first = trained
    path = tmp_path / "checkpoint.pt"
    write_checkpoint_file(path, {**read_checkpoint_file(first / "checkpoint.pt"), "version": 9})
    with pytest.raises(CheckpointError, match="format version 9; this neorl-torch reads "
                                              "version 2"):
        read_checkpoint_file(path)


def test_an_object_array_cannot_be_written_and_no_temp_file_stays(tmp_path):
    path = tmp_path / "c.pt"
    with pytest.raises(TypeError, match="Python objects"):
        write_checkpoint_file(path, {"version": 2, "x": np.array([object()])})
    assert os.listdir(tmp_path) == []
