"""The encoder shipped in the package: its digest, its contents, the rebuild, and who reads it.

The full rebuild (a few minutes) is ``make encoder``; here the rebuild's mechanics run on a
tiny config: the same command trains it twice into files of the same bytes, and says when a
digest differs.
"""

from __future__ import annotations

import hashlib
import re
import shutil

import pytest

from neorl_torch.config import ConfigError
from neorl_torch.envs import shipped_encoder
from neorl_torch.envs.maze_encoder import EncoderConfig, load_encoder
from neorl_torch.envs.watermaze import WaterMazeConfig
from neorl_torch.studies import neorl_arm
from neorl_torch.train.neorl_params import NeoRLArmParams

#: As tests/envs/test_maze_encoder.py's: about a second of training.
TINY = EncoderConfig(num_worlds=2, steps_per_world=120, frame_stride=2, eval_worlds=1,
                     batch_size=32, channels=(4, 4), decoder_hidden=8, epochs=1)


def test_the_shipped_file_has_the_recorded_digest_and_is_a_sound_encoder():
    path = shipped_encoder.shipped_encoder_file()
    assert hashlib.sha256(path.read_bytes()).hexdigest() == shipped_encoder.SHIPPED_SHA256
    assert path.stat().st_size < 200_000  # small package data
    encoder, metadata = load_encoder(path)
    assert metadata["config"] == shipped_encoder.shipped_config() == EncoderConfig()
    stats = metadata["stats"]
    assert stats["train_frames"] == 16 * 6400 // 4 and stats["eval_frames"] == 4 * 6400 // 4
    # It carries position (a linear probe on held-out frames) and reconstructs far better than
    # the mean frame: what the latent agent needs.
    assert min(stats["r2_all"]) > 0.95
    assert stats["eval_mse"] < 0.25 * stats["eval_mse_mean_image"]
    assert encoder.latent_dim == 4 and encoder.image_size == 32


def test_a_changed_shipped_file_is_refused_naming_both_digests(tmp_path, monkeypatch):
    changed = tmp_path / "watermaze_encoder.pt"
    shutil.copyfile(shipped_encoder.SHIPPED_FILE, changed)
    data = bytearray(changed.read_bytes())
    data[-100] ^= 1
    changed.write_bytes(bytes(data))
    monkeypatch.setattr(shipped_encoder, "SHIPPED_FILE", changed)
    with pytest.raises(ValueError, match=f"has SHA-256 {hashlib.sha256(data).hexdigest()}, "
                                         f"this code ships {shipped_encoder.SHIPPED_SHA256}"):
        shipped_encoder.shipped_encoder_file()
    monkeypatch.setattr(shipped_encoder, "SHIPPED_FILE", tmp_path / "gone.pt")
    with pytest.raises(ValueError, match="is missing"):
        shipped_encoder.shipped_encoder_file()


def test_the_rebuild_gives_the_same_bytes_twice_and_says_when_a_digest_differs(
        tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(shipped_encoder, "shipped_config", lambda: TINY)
    monkeypatch.setattr(shipped_encoder, "SHIPPED_SHA256", "0" * 64)
    first = tmp_path / "first.pt"
    assert shipped_encoder.main(["--rebuild", "--out", str(first)]) == 1
    digest = hashlib.sha256(first.read_bytes()).hexdigest()
    out, err = capsys.readouterr()
    assert f"SHA-256 {digest}" in out and "not rebuilt bit for bit" in err
    monkeypatch.setattr(shipped_encoder, "SHIPPED_SHA256", digest)
    second = tmp_path / "sub" / "second.pt"
    assert shipped_encoder.main(["--rebuild", "--out", str(second)]) == 0
    assert second.read_bytes() == first.read_bytes()
    assert "rebuilt bit for bit" in capsys.readouterr().out


def test_the_check_reads_the_shipped_file_and_trains_nothing(monkeypatch, capsys):
    def refuse(*args, **kwargs):
        raise AssertionError("--check trained an encoder")

    monkeypatch.setattr("neorl_torch.envs.maze_encoder.train_encoder", refuse)
    assert shipped_encoder.main(["--check"]) == 0
    assert shipped_encoder.SHIPPED_SHA256 in capsys.readouterr().out


def test_latent_arms_read_the_shipped_encoder_by_default(monkeypatch):
    assert NeoRLArmParams().encoder == shipped_encoder.SHIPPED == "shipped"
    monkeypatch.setattr(neorl_arm, "ensure_encoder", lambda *a: pytest.fail("trained"))
    assert neorl_arm.encoder_file("shipped", WaterMazeConfig(), "latent") \
        == shipped_encoder.SHIPPED_FILE
    # Fields that do not change the frames (the platform is never drawn) do not matter.
    assert neorl_arm.encoder_file(
        "shipped", WaterMazeConfig(platform_position=(80.0, 170.0), agent_damping=0.9), "latent"
    ) == shipped_encoder.SHIPPED_FILE


@pytest.mark.parametrize(("maze", "named"), [
    (WaterMazeConfig(image_size=16), "image_size=16 (the encoder was trained on image_size=32)"),
    (WaterMazeConfig(world_size=200.0), "world_size=200.0"),
    (WaterMazeConfig(platform_radius=9.0), "platform_radius=9.0"),
])
def test_the_shipped_encoder_is_refused_for_a_maze_of_other_frames(maze, named):
    with pytest.raises(ConfigError, match=rf"latent\.encoder is 'shipped'.*{re.escape(named)}"):
        neorl_arm.encoder_file("shipped", maze, "latent")


def test_an_encoder_path_is_trained_there_when_missing(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(neorl_arm, "ensure_encoder", lambda path, maze: calls.append(path) or path)
    assert neorl_arm.encoder_file(str(tmp_path / "mine.pt"), WaterMazeConfig(), "latent") \
        == str(tmp_path / "mine.pt")
    assert calls == [str(tmp_path / "mine.pt")]


def test_the_shipped_file_is_package_data():
    import tomllib

    from neorl_torch.envs.shipped_encoder import SHIPPED_FILE

    pyproject = tomllib.loads((SHIPPED_FILE.parents[2] / "pyproject.toml").read_text())
    assert SHIPPED_FILE.name in pyproject["tool"]["setuptools"]["package-data"]["neorl_torch.envs"]
