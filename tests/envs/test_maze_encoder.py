"""The water-maze autoencoder: shapes, save/load, determinism, learning, config errors, CLI."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from neorl_torch.envs.maze_encoder import (
    MACHINE_STATS,
    BroadcastDecoder,
    ConvAutoencoder,
    EncoderConfig,
    collect_frames,
    linear_probe_r2,
    load_encoder,
    main,
    save_encoder,
    train_encoder,
)
from neorl_torch.envs.watermaze import WaterMazeConfig

#: A run of about a second: 2 x 300 / 2 = 300 training frames.
TINY = {"num_worlds": 2, "steps_per_world": 300, "frame_stride": 2, "eval_worlds": 1,
        "batch_size": 32, "channels": (8, 8), "decoder_hidden": 16}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("encoder") / "sub" / "encoder.pt"
    model, stats = train_encoder(EncoderConfig(epochs=4, **TINY), path)
    return model, stats, path


def test_shapes_and_latent_bounds():
    model = ConvAutoencoder(EncoderConfig(latent_dim=3))
    pixels = torch.rand(5, 1, 32, 32)
    latent, reconstruction = model(pixels)
    assert latent.shape == (5, 3) and reconstruction.shape == (5, 1, 32, 32)
    assert latent.abs().max() <= 1 and 0 <= reconstruction.min() and reconstruction.max() <= 1


def test_collect_frames_gives_the_mazes_pixels_and_positions():
    pixels, positions = collect_frames(WaterMazeConfig(), 2, 10, frame_stride=5, seed=0)
    assert pixels.shape == (4, 1, 32, 32) and pixels.dtype == np.float32
    assert positions.shape == (4, 2)
    again, _ = collect_frames(WaterMazeConfig(), 2, 10, frame_stride=5, seed=0)
    np.testing.assert_array_equal(pixels, again)


def test_a_tiny_training_run_reduces_the_reconstruction_loss(tiny_run):
    _, stats, _ = tiny_run
    assert stats["train_frames"] == 300 and stats["eval_frames"] == 150
    assert stats["loss_history"][-1] < stats["loss_history"][0]
    assert stats["eval_mse"] < stats["initial_eval_mse"]


def test_save_load_round_trip_gives_identical_outputs(tiny_run):
    model, stats, path = tiny_run
    encoder, metadata = load_encoder(path)
    assert metadata["config"] == EncoderConfig(epochs=4, **TINY)
    assert metadata["stats"] == {k: v for k, v in stats.items() if k not in MACHINE_STATS}
    assert set(MACHINE_STATS) <= set(stats)  # returned, printed, but not saved
    pixels = torch.rand(7, 1, 32, 32)
    model.eval()
    with torch.no_grad():
        torch.testing.assert_close(encoder(pixels), model.encoder(pixels), rtol=0, atol=0)
        torch.testing.assert_close(metadata["autoencoder"](pixels)[1], model(pixels)[1],
                                   rtol=0, atol=0)


def test_training_is_deterministic_for_a_seed(tiny_run):
    model, _, _ = tiny_run
    again, _ = train_encoder(EncoderConfig(epochs=4, **TINY))
    for (name, a), b in zip(model.state_dict().items(), again.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)


def test_a_saved_file_has_the_same_bytes_under_any_name(tiny_run, tmp_path):
    # torch.save to a path names the archive inside after the file; save_encoder does not, and
    # saves no timings, so the same training gives the same file (what a digest can pin).
    model, stats, path = tiny_run
    other = dict(stats, train_seconds=stats["train_seconds"] + 1.0)
    save_encoder(model, EncoderConfig(epochs=4, **TINY), other, tmp_path / "another-name.pt")
    assert (tmp_path / "another-name.pt").read_bytes() == path.read_bytes()


def test_initial_weights_are_torchs_defaults_drawn_from_the_generator():
    # The reference: torch's own layers and randn under torch.manual_seed, in the order the
    # encoder and then the decoder make them.
    config = EncoderConfig(seed=11, channels=(3, 5), latent_dim=2, decoder_hidden=6)
    torch.manual_seed(11)
    first = torch.nn.Conv2d(1, 3, 4, stride=2, padding=1)
    second = torch.nn.Conv2d(3, 5, 3, padding=1)
    to_latent = torch.nn.Linear(10, 2)
    from_latent = torch.nn.Linear(2, 12)
    from_coords = torch.randn(2, 1, 1, 6)
    state = torch.random.get_rng_state()
    model = ConvAutoencoder(config)
    assert torch.equal(torch.random.get_rng_state(), state)  # the global generator untouched
    expected = {
        "encoder.convs.0.weight": first.weight, "encoder.convs.0.bias": first.bias,
        "encoder.convs.2.weight": second.weight, "encoder.convs.2.bias": second.bias,
        "encoder.to_latent.weight": to_latent.weight, "encoder.to_latent.bias": to_latent.bias,
        "decoder.from_latent.weight": from_latent.weight,
        "decoder.from_latent.bias": from_latent.bias, "decoder.from_coords": from_coords,
    }
    got = model.state_dict()
    for name, value in expected.items():
        torch.testing.assert_close(got[name], value.detach(), rtol=0, atol=0, msg=name)
    # Bounds of torch's default: weight and bias uniform in +-1 / sqrt(fan_in) (16 for conv 0).
    assert got["encoder.convs.0.weight"].abs().max() <= 0.25
    # A decoder alone, with no generator, is the same whatever torch's global generator holds.
    torch.manual_seed(1)
    a = BroadcastDecoder(8, 2, 4).state_dict()
    torch.manual_seed(2)
    b = BroadcastDecoder(8, 2, 4).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_training_leaves_the_global_rng_alone():
    state = torch.random.get_rng_state()
    train_encoder(EncoderConfig(epochs=0, **TINY))
    assert torch.equal(torch.random.get_rng_state(), state)


def test_linear_probe_r2_is_one_for_an_affine_latent_and_zero_for_noise():
    rng = np.random.default_rng(0)
    position = rng.uniform(12, 238, (400, 2))
    latent = np.concatenate([position @ np.array([[0.01, 0.002], [-0.003, 0.008]]) - 1,
                             rng.normal(size=(400, 2))], axis=1)
    r2 = linear_probe_r2(latent[:200], position[:200], latent[200:], position[200:])
    np.testing.assert_allclose(r2, [1.0, 1.0], atol=1e-9)
    noise = rng.normal(size=(400, 4))
    assert linear_probe_r2(noise[:200], position[:200], noise[200:], position[200:]).max() < 0.1


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"latent_dim": 0}, "latent_dim"),
        ({"channels": ()}, "channels"),
        ({"channels": (8, 0)}, "channels"),
        ({"epochs": -1}, "epochs"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"pooled_loss_weight": -1.0}, "pooled_loss_weight"),
        ({"maze": WaterMazeConfig(image_size=33)}, "maze"),
        ({"threads": 0}, "threads"),
    ],
)
def test_bad_config_raises_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=re.escape(f"EncoderConfig.{field} must be")):
        EncoderConfig(**changes)


def test_cli_trains_saves_and_reports(tmp_path, capsys):
    out = tmp_path / "encoder.pt"
    stats = main(["--out", str(out), "--epochs", "1", "--num-worlds", "2",
                  "--steps-per-world", "120"])
    printed = capsys.readouterr().out
    assert out.exists() and "position probe R^2" in printed and "reconstruction MSE" in printed
    assert set(stats) >= {"eval_mse", "r2_all", "r2_pair", "best_pair"}
