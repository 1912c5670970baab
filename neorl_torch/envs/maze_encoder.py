"""A small convolutional autoencoder of water-maze frames: pixels -> a bounded latent of few dims.

The latent is a 2-D-ish Euclidean space for neoRL to navigate (a latent NRES modality): it must
carry the agent's position. It is learned self-supervised, from frames of uniform-random
exploration; the true position is used only to *evaluate* the latent (a linear probe), never to
train it.

Design, and why:

- Encoder: a deep spatial autoencoder's (Finn et al. 2016). Convolutions give feature maps, a
  spatial softmax turns each into a feature point (the expected x, y of its activation), and a
  linear layer maps the feature points to ``latent_dim`` units squashed by ``tanh``, so the latent
  lives in ``[-1, 1]^d`` where tile maps can cut it. Feature points move with the agent (the only
  thing that moves) from the first step, so the latent never collapses to a constant; a plain
  conv-and-MLP encoder did, or saturated its tanh, in most of our trials.
- Decoder: a separable spatial-broadcast decoder (after Watters et al. 2019): a learned
  background (the fixed cues) and one sprite whose profile along each axis is a softmax over a
  per-coordinate MLP of (latent, coordinate). It can only draw the agent where a simple function
  of the latent says, which keeps that function, and so the latent, close to the position.
- Loss: mean squared error of the reconstruction, plus the same error on 2x2- and 4x4-pooled
  images: the agent is a disc of a few pixels, and the pooled terms make the loss fall smoothly
  as the drawn disc nears the true one. Position-agnostic, so still self-supervised.

Run ``python -m neorl_torch.envs.maze_encoder --out artifacts/watermaze_encoder.pt`` to train,
save and print reconstruction loss and position-probe R^2. With the defaults (25,600 frames of
16 mazes, 8 epochs, one thread; about 100 s of CPU on an idle core) we measured a held-out MSE of
0.00061 (the mean frame: 0.0055) and a held-out linear position probe R^2 of 0.980 (x) and 0.985 (y)
from all 4 latent dims, 0.970 and 0.982 from the best two. The package ships the encoder these
defaults train (:mod:`neorl_torch.envs.shipped_encoder`, with its digest and the command that
rebuilds it bit for bit).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import itertools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from neorl_torch.config import shown
from neorl_torch.envs.watermaze import WaterMaze, WaterMazeConfig
from neorl_torch.files import write_atomically

#: Version of the saved file's layout.
FORMAT_VERSION = 1


@dataclass(frozen=True)
class EncoderConfig:
    """Architecture, data and training of the water-maze autoencoder.

    Every value is checked on construction; a bad one raises ``ValueError`` naming the field.
    """

    # Architecture
    latent_dim: int = 4
    """units of the latent (tanh-bounded, in [-1, 1])"""
    channels: tuple[int, ...] = (16, 16)
    """encoder convolutions' output channels (the first halves the image); the last is the
    number of feature points"""
    decoder_hidden: int = 64
    """units of each hidden layer of the per-pixel decoder MLP"""
    # Data: uniform-random exploration of the water maze
    maze: WaterMazeConfig = field(default_factory=WaterMazeConfig)
    """the maze whose frames are encoded (its image_size is the encoder's input size)"""
    num_worlds: int = 16
    """mazes explored in parallel to collect training frames"""
    steps_per_world: int = 6_400
    """random-action steps of each maze"""
    frame_stride: int = 4
    """keep every frame_stride-th frame (num_worlds * steps_per_world / frame_stride frames)"""
    eval_worlds: int = 4
    """further mazes (other ids) whose frames are held out for evaluation"""
    # Training
    epochs: int = 8
    """passes over the training frames"""
    batch_size: int = 128
    """frames per gradient step"""
    learning_rate: float = 5e-3
    """Adam's step size (cosine-decayed to zero over training)"""
    pooled_loss_weight: float = 1.0
    """weight of each pooled (2x2, 4x4) reconstruction error against the full-resolution one"""
    seed: int = 0
    """seed of data collection, initialisation and batching"""
    threads: int | None = 1
    """torch threads during training (None leaves torch's setting); one is fastest for these
    small convolutions on a shared CPU, and keeps results independent of the core count"""

    def __post_init__(self) -> None:
        for name, low in (("latent_dim", 1), ("decoder_hidden", 1),
                          ("num_worlds", 1), ("steps_per_world", 1), ("frame_stride", 1),
                          ("eval_worlds", 1), ("epochs", 0), ("batch_size", 1), ("seed", 0)):
            _require_int(self, name, low)
        if self.threads is not None:
            _require_int(self, "threads", 1)
        channels = self.channels
        if not isinstance(channels, (tuple, list)) or not channels or not all(
                isinstance(c, int) and not isinstance(c, bool) and c >= 1 for c in channels):
            _fail("channels", channels, "a non-empty tuple of integers >= 1")
        object.__setattr__(self, "channels", tuple(channels))
        if not isinstance(self.maze, WaterMazeConfig):
            _fail("maze", self.maze, "a WaterMazeConfig")
        if self.maze.image_size % 2:
            _fail("maze", self.maze, "a maze config with an even image_size")
        for name, ok, allowed in (
            ("learning_rate", lambda v: v > 0, "a finite number > 0"),
            ("pooled_loss_weight", lambda v: v >= 0, "a finite number >= 0"),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not ok(v):
                _fail(name, v, allowed)

    def to_dict(self) -> dict[str, Any]:
        """Plain types only (for ``torch.save`` files that load with ``weights_only=True``)."""
        d = dataclasses.asdict(self)
        d["channels"] = list(self.channels)
        d["maze"]["platform_position"] = list(self.maze.platform_position)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EncoderConfig:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        maze = dict(d.pop("maze"))
        maze["platform_position"] = tuple(maze["platform_position"])
        d["channels"] = tuple(d["channels"])
        return cls(**d, maze=WaterMazeConfig(**maze))


def _fail(name: str, value: object, allowed: str) -> None:
    raise ValueError(f"EncoderConfig.{name} must be {allowed}, got {name}={value!r}")


def _require_int(config: EncoderConfig, name: str, low: int) -> None:
    value = getattr(config, name)
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        _fail(name, value, f"an integer >= {low}")


# ---------------------------------------------------------------------------------- networks
def _layer(cls: type[nn.Conv2d] | type[nn.Linear], generator: torch.Generator, *args: Any,
           **kwargs: Any) -> nn.Module:
    """``cls(*args, **kwargs)`` with torch's default initial weights drawn from ``generator``.

    The layer is built without initialising it (``skip_init``: nothing drawn from torch's global
    generator), then given what its ``reset_parameters`` draws, in the same order and with the
    same bounds: the weight from ``kaiming_uniform_(a=sqrt(5))``, the bias uniform in
    ``[-1 / sqrt(fan_in), 1 / sqrt(fan_in)]``. With a generator seeded s the weights are those
    that ``torch.manual_seed(s)`` and a plain ``cls(...)`` give.
    """
    layer = torch.nn.utils.skip_init(cls, *args, **kwargs)
    with torch.no_grad():
        nn.init.kaiming_uniform_(layer.weight, a=math.sqrt(5), generator=generator)
        if layer.bias is not None:
            fan_in, _ = nn.init._calculate_fan_in_and_fan_out(layer.weight)
            bound = 1 / math.sqrt(fan_in) if fan_in > 0 else 0
            nn.init.uniform_(layer.bias, -bound, bound, generator=generator)
    return layer


def _coordinate_grid(size: int) -> torch.Tensor:
    """Pixel-centre coordinates in [-1, 1], [2, size, size]: channel 0 is x, channel 1 is y."""
    c = (torch.arange(size, dtype=torch.float32) + 0.5) / size * 2.0 - 1.0
    y, x = torch.meshgrid(c, c, indexing="ij")
    return torch.stack([x, y])


class PixelEncoder(nn.Module):
    """Pixels [N, 1, H, H] in [0, 1] -> latent [N, latent_dim] in [-1, 1].

    A deep spatial autoencoder's encoder (Finn et al. 2016): convolutions give C feature maps at
    half resolution; a spatial softmax turns each map into the expected (x, y) of its activation,
    a feature point in [-1, 1]^2; a linear layer maps the 2 C feature-point coordinates to the
    latent, squashed by ``tanh``. Feature points follow whatever moves in the image (here only
    the agent) from the first step of training, and linearly, which is what a navigable latent
    needs.

    Args:
        image_size (int): H (even).
        latent_dim (int): d.
        channels (tuple of int): output channels of a stride-2 4x4 convolution, then of 3x3
            convolutions at half resolution; the last is C, the number of feature points.
        generator (torch.Generator, optional): draws the initial weights (torch's default
            initialisation); default a fresh generator seeded 0. torch's global generator is
            never used.
    """

    def __init__(self, image_size: int = 32, latent_dim: int = 4,
                 channels: tuple[int, ...] = (16, 16),
                 generator: torch.Generator | None = None) -> None:
        super().__init__()
        generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.image_size, self.latent_dim, self.channels = image_size, latent_dim, tuple(channels)
        layers: list[nn.Module] = []
        previous = 1
        for i, c in enumerate(channels):
            conv = _layer(nn.Conv2d, generator, previous, c, 4, stride=2, padding=1) if i == 0 \
                else _layer(nn.Conv2d, generator, previous, c, 3, padding=1)
            # ELU, not ReLU: a unit that no frame activates would stop learning for good.
            layers += [conv, nn.ELU()] if i < len(channels) - 1 else [conv]
            previous = c
        self.convs = nn.Sequential(*layers)
        side = image_size // 2
        grid = _coordinate_grid(side).flatten(1)  # [2, side * side]: x, y of each cell
        self.register_buffer("grid", grid, persistent=False)
        self.log_temperature = nn.Parameter(torch.zeros(previous))
        self.to_latent = _layer(nn.Linear, generator, 2 * previous, latent_dim)

    def feature_points(self, pixels: torch.Tensor) -> torch.Tensor:
        """Expected (x, y) of each feature map's softmax, [N, 1, H, H] -> [N, C, 2]."""
        maps = self.convs(pixels).flatten(2)  # [N, C, side * side]
        attention = torch.softmax(maps * self.log_temperature.exp()[:, None], dim=-1)
        return attention @ self.grid.T  # [N, C, 2]

    def preactivation(self, pixels: torch.Tensor) -> torch.Tensor:
        """The latent before its tanh, [N, 1, H, H] -> [N, d]."""
        return self.to_latent(self.feature_points(pixels).flatten(1))

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """Encode a batch of frames, [N, 1, H, H] -> [N, d] in [-1, 1]."""
        return torch.tanh(self.preactivation(pixels))


class BroadcastDecoder(nn.Module):
    """Latent [N, d] -> pixels [N, 1, H, H] in [0, 1]: a learned background and one sprite.

    A separable spatial-broadcast decoder. The latent is broadcast along each image axis and
    joined with the coordinate on it; a small MLP per axis gives logits whose softmax over the
    axis is where the sprite lies along it, ``p_x`` [N, H] and ``p_y`` [N, H] (each sums to 1).
    The sprite's coverage is ``m = 1 - exp(-area * p_y[y] * p_x[x])`` and the image
    ``background * (1 - m) + ink * m``, with a learned background image (the fixed cues), ink
    level and sprite area. Cheap (2 H MLP evaluations per frame, not H^2); and as softmaxes never
    saturate to zero everywhere, the profiles keep getting the residual's projection on their
    axis as gradient wherever the drawn sprite is, so the decoder cannot settle on the mean frame.

    Args:
        image_size (int): H.
        latent_dim (int): d.
        hidden (int): units of each of the two hidden layers of each axis' MLP.
        generator (torch.Generator, optional): draws the initial weights; default a fresh
            generator seeded 0 (torch's global generator is never used).
    """

    def __init__(self, image_size: int = 32, latent_dim: int = 4, hidden: int = 64,
                 generator: torch.Generator | None = None) -> None:
        super().__init__()
        g = generator if generator is not None else torch.Generator().manual_seed(0)
        self.image_size = image_size
        c = (torch.arange(image_size, dtype=torch.float32) + 0.5) / image_size * 2.0 - 1.0
        self.register_buffer("coords", c[:, None], persistent=False)  # [H, 1] in [-1, 1]
        # One MLP per axis, both evaluated at once: weights carry a leading [2 axes] dim.
        self.from_latent = _layer(nn.Linear, g, latent_dim, 2 * hidden)
        self.from_coords = nn.Parameter(torch.randn(2, 1, 1, hidden, generator=g))
        self.hidden_weight = nn.Parameter(
            torch.randn(2, hidden, hidden, generator=g) / math.sqrt(hidden))
        self.hidden_bias = nn.Parameter(torch.zeros(2, 1, hidden))
        self.out_weight = nn.Parameter(torch.randn(2, hidden, 1, generator=g) / math.sqrt(hidden))
        # Logits of the background (set from the data's mean frame before training), of the ink,
        # and the sprite's area in image pixels (softplus; starts near a 3-pixel disc's 7).
        self.background = nn.Parameter(torch.zeros(1, 1, image_size, image_size))
        self.ink = nn.Parameter(torch.tensor(-2.0))
        self.area = nn.Parameter(torch.tensor(7.0))

    def profiles(self, latent: torch.Tensor) -> torch.Tensor:
        """Where the sprite lies along x and along y, [2, N, H], each row summing to 1."""
        n, hidden = latent.shape[0], self.hidden_weight.shape[-1]
        h = self.from_latent(latent).view(n, 2, hidden).transpose(0, 1)[:, :, None, :]
        h = F.relu(h + self.coords[None, None] * self.from_coords)  # [2, N, H, hidden]
        h = F.relu(h.reshape(2, -1, hidden) @ self.hidden_weight + self.hidden_bias)
        logits = (h @ self.out_weight).view(2, n, self.image_size)
        return torch.softmax(logits, dim=-1)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        """Decode a batch of latents, [N, d] -> [N, 1, H, H]."""
        p = self.profiles(latent)
        density = (p[1][:, :, None] * p[0][:, None, :])[:, None]  # [N, 1, H(y), H(x)]
        mask = 1.0 - torch.exp(-F.softplus(self.area) * density)
        background = torch.sigmoid(self.background)
        return background * (1.0 - mask) + torch.sigmoid(self.ink) * mask


class ConvAutoencoder(nn.Module):
    """Encoder and decoder together; ``forward`` returns (latent, reconstruction).

    The initial weights are drawn from ``generator`` (default: a fresh one seeded
    ``config.seed``), the encoder's first, then the decoder's.
    """

    def __init__(self, config: EncoderConfig, generator: torch.Generator | None = None) -> None:
        super().__init__()
        H, d = config.maze.image_size, config.latent_dim
        g = generator if generator is not None else torch.Generator().manual_seed(config.seed)
        self.encoder = PixelEncoder(H, d, config.channels, generator=g)
        self.decoder = BroadcastDecoder(H, d, config.decoder_hidden, generator=g)

    def forward(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """[N, 1, H, H] -> (latent [N, d], reconstruction [N, 1, H, H])."""
        latent = self.encoder(pixels)
        return latent, self.decoder(latent)


def reconstruction_loss(reconstruction: torch.Tensor, pixels: torch.Tensor,
                        pooled_weight: float = 1.0) -> torch.Tensor:
    """MSE at full resolution plus ``pooled_weight`` times the MSE of 2x2 and 4x4 pooled images."""
    loss = F.mse_loss(reconstruction, pixels)
    if pooled_weight:
        for k in (2, 4):
            if pixels.shape[-1] % k == 0:
                loss = loss + pooled_weight * F.mse_loss(
                    F.avg_pool2d(reconstruction, k), F.avg_pool2d(pixels, k))
    return loss


# ---------------------------------------------------------------------------------- data
def collect_frames(maze_config: WaterMazeConfig, num_worlds: int, steps_per_world: int,
                   frame_stride: int = 1, seed: int = 0, first_world_id: int = 0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Frames of uniform-random exploration of the water maze.

    Args:
        maze_config (WaterMazeConfig): the maze.
        num_worlds (int): mazes explored together (ids ``first_world_id ...``).
        steps_per_world (int): random-action steps of each maze.
        frame_stride (int): keep the frame after every frame_stride-th step.
        seed (int): seed of the mazes and of the actions.
        first_world_id (int): id of the first maze (held-out sets use other ids).

    Returns:
        pixels (ndarray, [N, 1, H, H] float32): the frames, N = num_worlds * (steps // stride).
        positions (ndarray, [N, 2] float64): the agent's position in each frame (px); for
            evaluation only.
    """
    ids = np.arange(first_world_id, first_world_id + num_worlds)
    maze = WaterMaze(maze_config, num_worlds, seed=seed, world_ids=ids)
    maze.reset()
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(first_world_id, 2)))
    kept = steps_per_world // frame_stride
    H = maze_config.image_size
    pixels = np.empty((kept, num_worlds, 1, H, H), dtype=np.float32)
    positions = np.empty((kept, num_worlds, 2))
    for t in range(kept * frame_stride):
        maze.step(rng.integers(0, 4, num_worlds))
        if (t + 1) % frame_stride == 0:
            i = t // frame_stride
            positions[i] = maze.agent_position
            pixels[i] = maze.pixels(positions[i])
    return pixels.reshape(-1, 1, H, H), positions.reshape(-1, 2)


# ---------------------------------------------------------------------------------- probes
def linear_probe_r2(train_latent: np.ndarray, train_target: np.ndarray,
                    test_latent: np.ndarray, test_target: np.ndarray) -> np.ndarray:
    """R^2 on held-out data of an affine least-squares fit of each target column.

    Returns:
        ndarray, [K]: one R^2 per target column (K = 2 for x, y).
    """
    def design(z: np.ndarray) -> np.ndarray:
        return np.concatenate([z, np.ones((len(z), 1))], axis=1)

    coef, *_ = np.linalg.lstsq(design(train_latent), train_target, rcond=None)
    residual = test_target - design(test_latent) @ coef
    total = test_target - test_target.mean(axis=0)
    return 1.0 - (residual ** 2).sum(axis=0) / (total ** 2).sum(axis=0)


def position_probes(train_latent: np.ndarray, train_position: np.ndarray,
                    test_latent: np.ndarray, test_position: np.ndarray) -> dict[str, Any]:
    """How well the latent carries position: linear probes from all dims and from the best pair.

    Returns:
        dict: ``r2_all`` [x, y] and ``r2_all_mean`` from all latent dims; ``best_pair`` (two
        dims) and its ``r2_pair`` [x, y] and ``r2_pair_mean``.
    """
    r2_all = linear_probe_r2(train_latent, train_position, test_latent, test_position)
    out: dict[str, Any] = {"r2_all": r2_all.tolist(), "r2_all_mean": float(r2_all.mean())}
    d = train_latent.shape[1]
    if d >= 2:
        best = max(
            itertools.combinations(range(d), 2),
            key=lambda p: linear_probe_r2(train_latent[:, p], train_position,
                                          test_latent[:, p], test_position).mean(),
        )
        r2 = linear_probe_r2(train_latent[:, best], train_position, test_latent[:, best],
                             test_position)
        out.update(best_pair=list(best), r2_pair=r2.tolist(), r2_pair_mean=float(r2.mean()))
    return out


@torch.no_grad()
def encode(encoder: nn.Module, pixels: np.ndarray | torch.Tensor, batch_size: int = 1024
           ) -> np.ndarray:
    """Latents of many frames, in batches; [N, 1, H, H] -> [N, d] float32 numpy."""
    pixels = torch.as_tensor(pixels)
    encoder.eval()
    return torch.cat([encoder(pixels[i:i + batch_size])
                      for i in range(0, len(pixels), batch_size)]).numpy()


@torch.no_grad()
def _mean_loss(model: ConvAutoencoder, pixels: torch.Tensor, batch_size: int = 1024
               ) -> float:
    """Plain reconstruction MSE (full resolution) over a data set."""
    model.eval()
    total = 0.0
    for i in range(0, len(pixels), batch_size):
        x = pixels[i:i + batch_size]
        total += F.mse_loss(model(x)[1], x, reduction="sum").item()
    return total / pixels.numel()


# ---------------------------------------------------------------------------------- training
def train_encoder(config: EncoderConfig | None = None, path: str | Path | None = None,
                  verbose: bool = False) -> tuple[ConvAutoencoder, dict[str, Any]]:
    """Collect frames, train the autoencoder, evaluate it, and save it to ``path``.

    Deterministic for a given config (and thread count): the data, the initial weights and the
    batch order all come from ``config.seed``.

    Args:
        config (EncoderConfig, optional): what to train; defaults to ``EncoderConfig()``.
        path (str or Path, optional): where to ``torch.save`` ``{format_version, state_dict,
            config, stats}``; parent folders are made. Nothing is written when ``None``.
        verbose (bool): print the loss after every epoch.

    Returns:
        model (ConvAutoencoder): the trained autoencoder (``model.encoder`` is the encoding half).
        stats (dict): frame counts, seconds spent, reconstruction MSE per epoch (``loss_history``,
            with pooled terms), plain MSE on train and held-out frames (``train_mse``,
            ``eval_mse``; ``initial_eval_mse`` before training and ``eval_mse_mean_image`` of
            the constant mean-frame predictor for scale), and the position probes of
            :func:`position_probes` on held-out frames.
    """
    config = config if config is not None else EncoderConfig()
    threads = torch.get_num_threads()
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    try:
        return _train(config, path, verbose)
    finally:
        torch.set_num_threads(threads)


def _train(config: EncoderConfig, path: str | Path | None, verbose: bool
           ) -> tuple[ConvAutoencoder, dict[str, Any]]:
    # COLLECT FRAMES (uniform-random actions; positions kept for evaluation only)
    start = time.perf_counter()
    train_px, train_pos = collect_frames(config.maze, config.num_worlds, config.steps_per_world,
                                         config.frame_stride, config.seed)
    eval_px, eval_pos = collect_frames(
        config.maze, config.eval_worlds, config.steps_per_world, config.frame_stride,
        config.seed, first_world_id=config.num_worlds)
    collect_seconds = time.perf_counter() - start

    # INIT NETWORK (generators of their own: torch's global one is neither used nor changed)
    model = ConvAutoencoder(config, generator=torch.Generator().manual_seed(config.seed))
    generator = torch.Generator().manual_seed(config.seed)  # the batch order
    x_train, x_eval = torch.from_numpy(train_px), torch.from_numpy(eval_px)
    with torch.no_grad():  # the background starts as the data's mean frame
        model.decoder.background.copy_(torch.logit(x_train.mean(0, keepdim=True).clamp(0.02, 0.98)))
    n = len(x_train)
    steps_per_epoch = math.ceil(n / config.batch_size)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(
        optimiser, T_max=max(1, config.epochs * steps_per_epoch))

    initial_eval_mse = _mean_loss(model, x_eval)

    # TRAIN (self-supervised: reconstruction only)
    start, cpu_start = time.perf_counter(), time.process_time()
    history = []
    for epoch in range(config.epochs):
        model.train()
        order = torch.randperm(n, generator=generator)
        total = 0.0
        for i in range(0, n, config.batch_size):
            x = x_train[order[i:i + config.batch_size]]
            loss = reconstruction_loss(model(x)[1], x, config.pooled_loss_weight)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            schedule.step()
            total += loss.item() * len(x)
        history.append(total / n)
        if verbose:
            print(f"epoch {epoch + 1}/{config.epochs}: loss {history[-1]:.5f} "
                  f"({time.perf_counter() - start:.0f} s, "
                  f"{time.process_time() - cpu_start:.0f} s of CPU)", flush=True)
    train_seconds = time.perf_counter() - start
    train_cpu_seconds = time.process_time() - cpu_start

    # EVALUATE (the true position enters here, and only here)
    model.eval()
    mean_image = x_train.mean(dim=0, keepdim=True)
    stats: dict[str, Any] = {
        "train_frames": n,
        "eval_frames": len(x_eval),
        "collect_seconds": collect_seconds,
        "train_seconds": train_seconds,
        "train_cpu_seconds": train_cpu_seconds,
        "loss_history": history,
        "train_mse": _mean_loss(model, x_train),
        "eval_mse": _mean_loss(model, x_eval),
        "initial_eval_mse": initial_eval_mse,
        "eval_mse_mean_image": F.mse_loss(mean_image.expand_as(x_eval), x_eval).item(),
    }
    stats.update(position_probes(encode(model.encoder, x_train), train_pos,
                                 encode(model.encoder, x_eval), eval_pos))
    if path is not None:
        save_encoder(model, config, stats, path)
    return model, stats


#: Training stats of the machine rather than of the encoder (seconds spent): printed, not saved,
#: so that a file's bytes depend only on its weights, config and the stats that they determine.
MACHINE_STATS = ("collect_seconds", "train_seconds", "train_cpu_seconds")


def save_encoder(model: ConvAutoencoder, config: EncoderConfig, stats: dict[str, Any],
                 path: str | Path) -> None:
    """``torch.save`` the autoencoder with its config and training stats (plain types).

    The stats saved leave out :data:`MACHINE_STATS`. The bytes are written as ``torch.save``
    makes them for an in-memory buffer (``torch.save`` to a path names the archive inside after
    the file), so the same training gives the same file, with the same SHA-256, under any name.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    torch.save({
        "format_version": FORMAT_VERSION,
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "config": config.to_dict(),
        "stats": {k: v for k, v in stats.items() if k not in MACHINE_STATS},
    }, buffer)
    write_atomically(path, buffer.getvalue())


def load_encoder(path: str | Path) -> tuple[PixelEncoder, dict[str, Any]]:
    """Load a file of :func:`train_encoder`: the encoding half and the metadata.

    Args:
        path (str or Path): the saved file.

    Returns:
        encoder (PixelEncoder): pixels [N, 1, H, H] in [0, 1] -> latent [N, d] in [-1, 1], in
            eval mode.
        metadata (dict): ``config`` (:class:`EncoderConfig`), ``stats`` (dict, less
            :data:`MACHINE_STATS`), ``autoencoder``
            (the whole :class:`ConvAutoencoder`, decoder included) and ``format_version``.
    """
    if not Path(path).is_file():
        raise ValueError(f"encoder file {str(path)!r} does not exist or is not a regular file")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # cut short, not a torch file, pickled objects: named, not raw
        cause = str(error).strip().splitlines()[0][:120] if str(error).strip() else ""
        raise ValueError(
            f"encoder file {str(path)!r} is damaged or not an encoder file (torch.load: "
            f"{type(error).__name__}{': ' + cause if cause else ''}); delete it to train it again"
        ) from None
    if not isinstance(saved, dict) or saved.get("format_version") != FORMAT_VERSION:
        version = saved.get("format_version") if isinstance(saved, dict) else None
        raise ValueError(
            f"encoder file {str(path)!r} has format_version {shown(version)}, this code reads "
            f"{FORMAT_VERSION}"
        )
    try:
        config = EncoderConfig.from_dict(saved["config"])
        model = ConvAutoencoder(config)
        model.load_state_dict(saved["state_dict"])
        bad = [k for k, v in model.state_dict().items() if not torch.isfinite(v).all()]
        if bad:
            raise ValueError(f"weights {bad[0]!r} hold values that are not finite")
        if not isinstance(saved["stats"], dict):
            raise TypeError(f"stats must be a dict, got {type(saved['stats']).__name__}")
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as error:
        cause = str(error).strip().splitlines()[0][:160] if str(error).strip() else ""
        raise ValueError(
            f"encoder file {str(path)!r} does not hold a sound encoder ({type(error).__name__}: "
            f"{cause}); delete it to train it again"
        ) from None
    model.eval()
    return model.encoder, {
        "config": config,
        "stats": saved["stats"],
        "autoencoder": model,
        "format_version": saved["format_version"],
    }


# ---------------------------------------------------------------------------------- CLI
def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Train the water-maze encoder, save it, print its reconstruction loss and probe R^2."""
    parser = argparse.ArgumentParser(
        prog="python -m neorl_torch.envs.maze_encoder", description=main.__doc__)
    parser.add_argument("--out", required=True, help="file to save the encoder to (torch.save)")
    defaults = EncoderConfig()
    parser.add_argument("--latent-dim", type=int, default=defaults.latent_dim)
    parser.add_argument("--epochs", type=int, default=defaults.epochs)
    parser.add_argument("--num-worlds", type=int, default=defaults.num_worlds)
    parser.add_argument("--steps-per-world", type=int, default=defaults.steps_per_world)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    config = EncoderConfig(latent_dim=args.latent_dim, epochs=args.epochs,
                           num_worlds=args.num_worlds, steps_per_world=args.steps_per_world,
                           seed=args.seed, threads=args.threads)
    _, stats = train_encoder(config, args.out, verbose=True)
    print(f"frames: {stats['train_frames']} train, {stats['eval_frames']} held out "
          f"(collected in {stats['collect_seconds']:.1f} s); trained in "
          f"{stats['train_seconds']:.1f} s")
    print(f"reconstruction MSE: train {stats['train_mse']:.5f}, held out {stats['eval_mse']:.5f} "
          f"(mean-frame predictor {stats['eval_mse_mean_image']:.5f})")
    print(f"position probe R^2 (held out), linear from all {config.latent_dim} dims: "
          f"x {stats['r2_all'][0]:.4f}, y {stats['r2_all'][1]:.4f}")
    if "best_pair" in stats:
        print(f"position probe R^2 (held out), best 2 dims {stats['best_pair']}: "
              f"x {stats['r2_pair'][0]:.4f}, y {stats['r2_pair'][1]:.4f}")
    print(f"saved to {args.out}")
    return stats


if __name__ == "__main__":
    main()
