"""The water-maze encoder shipped with the package: its file, its digest, and how to rebuild it.

``neorl_torch/envs/watermaze_encoder.pt`` is the autoencoder that
:func:`~neorl_torch.envs.maze_encoder.train_encoder` makes from :func:`shipped_config` (the
``EncoderConfig`` defaults: 25,600 frames of random exploration of 16 default mazes, 8 epochs,
seed 0, one torch thread), with the math libraries' code paths pinned
(:mod:`neorl_torch.code_paths`). Every latent neoRL arm whose ``encoder`` is ``shipped`` (the
default) reads it, so every user runs the same latent agent, and no study trains an encoder on
first use. The file is read like any other (``torch.load(weights_only=True)`` and
:func:`~neorl_torch.envs.maze_encoder.load_encoder`'s checks), after its SHA-256 is found equal
to :data:`SHIPPED_SHA256`.

Rebuild it bit for bit (``make encoder``; a few minutes of one core)::

    python -m neorl_torch.envs.shipped_encoder --rebuild

trains it again, writes it to ``--out`` (default ``artifacts/watermaze_encoder.rebuilt.pt``) and
exits 1 unless its SHA-256 is :data:`SHIPPED_SHA256`.
``python -m neorl_torch.envs.shipped_encoder --check`` checks the shipped file and prints its
training stats, training nothing.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path
from typing import Any

#: The value of a neoRL arm's ``encoder`` that names the shipped file (any other is a path).
SHIPPED = "shipped"
#: The shipped file (package data).
SHIPPED_FILE = Path(__file__).with_name("watermaze_encoder.pt")
#: SHA-256 of the shipped file's bytes, as ``sha256sum`` prints it.
SHIPPED_SHA256 = "e5f55f59d0b8414d50398d19ab1d82d556e40c86cf45581a7a2ee624a1a738c5"
#: The maze fields that change its frames (the agent's disc and its scale): an encoder trained on
#: one maze encodes another's frames only where these are equal.
FRAME_FIELDS = ("image_size", "world_size", "platform_radius")


def shipped_config() -> Any:
    """The ``EncoderConfig`` the shipped file is trained from: every default, one thread."""
    from neorl_torch.envs.maze_encoder import EncoderConfig

    return EncoderConfig(threads=1)


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def shipped_encoder_file() -> Path:
    """The shipped encoder's path, after checking its digest.

    Raises:
        ValueError: the file is missing or its SHA-256 is not :data:`SHIPPED_SHA256` (naming
            both digests).
    """
    if not SHIPPED_FILE.is_file():
        raise ValueError(f"the shipped encoder file {str(SHIPPED_FILE)!r} is missing; reinstall "
                         f"neorl-torch or rebuild it (make encoder)")
    found = file_sha256(SHIPPED_FILE)
    if found != SHIPPED_SHA256:
        raise ValueError(
            f"the shipped encoder file {str(SHIPPED_FILE)!r} has SHA-256 {found}, this code "
            f"ships {SHIPPED_SHA256}; reinstall neorl-torch or rebuild it (make encoder)")
    return SHIPPED_FILE


def frame_mismatch(trained_on: Any, maze: Any) -> str | None:
    """The first of :data:`FRAME_FIELDS` where two maze configs differ, as text (None if none)."""
    for name in FRAME_FIELDS:
        if getattr(trained_on, name) != getattr(maze, name):
            return (f"{name}={getattr(maze, name)!r} (the encoder was trained on "
                    f"{name}={getattr(trained_on, name)!r})")
    return None


def rebuild(out: str | Path) -> tuple[str, dict[str, Any]]:
    """Train the shipped encoder again into ``out``; returns its SHA-256 and training stats."""
    from neorl_torch.envs.maze_encoder import train_encoder

    _, stats = train_encoder(shipped_config(), out)
    return file_sha256(out), stats


def main(argv: list[str] | None = None) -> int:
    """Check the shipped water-maze encoder, or rebuild it and compare the digests."""
    parser = argparse.ArgumentParser(
        prog="python -m neorl_torch.envs.shipped_encoder", description=main.__doc__)
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true",
                      help="check the shipped file's SHA-256 and contents; print its stats")
    mode.add_argument("--rebuild", action="store_true",
                      help="train it again into --out and compare its SHA-256 with the shipped")
    parser.add_argument("--out", default="artifacts/watermaze_encoder.rebuilt.pt",
                        help="where --rebuild writes (default %(default)s)")
    args = parser.parse_args(argv)

    from neorl_torch.code_paths import code_path
    from neorl_torch.envs.maze_encoder import load_encoder

    if args.check:
        _, metadata = load_encoder(shipped_encoder_file())
        stats = metadata["stats"]
        print(f"{SHIPPED_FILE}: SHA-256 {SHIPPED_SHA256} (as recorded)")
        print(f"held-out reconstruction MSE {stats['eval_mse']:.5f} (mean frame "
              f"{stats['eval_mse_mean_image']:.5f}); position probe R^2 x {stats['r2_all'][0]:.4f},"
              f" y {stats['r2_all'][1]:.4f}")
        return 0
    print(f"training {shipped_config()} with code paths {code_path()}", flush=True)
    start = time.perf_counter()
    found, stats = rebuild(args.out)
    print(f"{args.out}: SHA-256 {found} ({time.perf_counter() - start:.0f} s; held-out MSE "
          f"{stats['eval_mse']:.5f}, position probe R^2 x {stats['r2_all'][0]:.4f}, "
          f"y {stats['r2_all'][1]:.4f})")
    if found != SHIPPED_SHA256:
        print(f"differs from the shipped file's {SHIPPED_SHA256}: not rebuilt bit for bit "
              f"(another code path, library version or training code)", file=sys.stderr)
        return 1
    print("equal to the shipped file's: rebuilt bit for bit")
    return 0


if __name__ == "__main__":
    sys.exit(main())
