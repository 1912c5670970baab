"""TensorBoard logging in one place: scalars in slash namespaces, hyperparameters, value maps.

Tags used by the trainers (x-axis: game steps since the agents were created):

- ``charts/proficiency``: reward per second of game time (R/s) in the logging interval (by
  default one 0.2 s bin), averaged over runs;
- ``charts/green_per_s``, ``charts/red_per_s``: catches per second, averaged over runs;
- ``losses/abs_td_error/<modality>``: mean |TD error| of the OVFs (neoRL) or of the Q-network;
- ``time/agent_steps_per_s``: agent-steps (env step + action + learning) per wall second;
- ``value_map/run<r>``: image of the desire-weighted value over the arena for a world snapshot.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.envs import render


class TBLogger:
    """A TensorBoard ``SummaryWriter`` with the project's conventions.

    Args:
        log_dir: folder of the event files.
        purge_step (int, optional): when resuming, drop events logged at or after this step by
            the interrupted run, so curves do not fold back.
    """

    def __init__(self, log_dir: str | Path, purge_step: int | None = None) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.log_dir = Path(log_dir)
        self.writer = SummaryWriter(str(self.log_dir), purge_step=purge_step, flush_secs=30)

    def hyperparameters(self, values: dict[str, Any]) -> None:
        """Write the hyperparameters once, as a Markdown table."""
        rows = "\n".join(f"|{key}|{value}|" for key, value in _flatten(values).items())
        self.writer.add_text("hyperparameters", f"|parameter|value|\n|-|-|\n{rows}", 0)

    def scalars(self, metrics: dict[str, float], step: int) -> None:
        """Log every (tag, value) pair at ``step``; non-finite values are skipped."""
        for tag, value in metrics.items():
            value = float(value)
            if np.isfinite(value):
                self.writer.add_scalar(tag, value, step)

    def image(self, tag: str, image: np.ndarray, step: int) -> None:
        """Log an RGB image [H, W, 3] uint8."""
        self.writer.add_image(tag, image, step, dataformats="HWC")

    def close(self) -> None:
        """Flush and close the event file."""
        self.writer.flush()
        self.writer.close()


def _flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def value_map_image(
    values: np.ndarray,
    creep_position: np.ndarray,
    creep_kind: np.ndarray,
    agent_position: np.ndarray,
    world_size: float,
    size: int = 200,
) -> np.ndarray:
    """A value map as an RGB image, with the world's creeps and agent drawn on top.

    Args:
        values (ndarray, [G, G]): value per grid cell (rows y, columns x).
        creep_position (ndarray, [C, 2]): positions of the snapshot's creeps.
        creep_kind (ndarray, [C]): kinds of the snapshot's creeps (0 green, otherwise red).
        agent_position (ndarray, [2]): where the agent was.
        world_size (float): W (px).
        size (int): image side (pixels).

    Returns:
        ndarray, [size, size, 3] uint8 (viridis: dark is low value, yellow high).
    """
    from matplotlib import colormaps

    v = np.asarray(values, dtype=np.float64)
    span = v.max() - v.min()
    unit = (v - v.min()) / span if span > 0 else np.zeros_like(v)
    grid = v.shape[0]
    rows = np.minimum((np.arange(size) * grid) // size, grid - 1)
    image = (colormaps["viridis"](unit[np.ix_(rows, rows)])[..., :3] * 255).astype(np.uint8)
    scale = size / world_size
    radius = 0.35 * world_size / grid + 2 / scale
    for centre, colour in [
        *(
            (p, render.GREEN if k == 0 else render.RED)
            for p, k in zip(creep_position, creep_kind, strict=True)
        ),
        (agent_position, render.AGENT),
    ]:
        _disc(image, np.asarray(centre) * scale, radius * scale, colour)
    return image


def _disc(
    image: np.ndarray, centre: np.ndarray, radius: float, colour: tuple[int, int, int]
) -> None:
    size = image.shape[0]
    ys, xs = np.ogrid[:size, :size]
    inside = (xs + 0.5 - centre[0]) ** 2 + (ys + 0.5 - centre[1]) ** 2 <= radius**2
    edge = inside & (
        (xs + 0.5 - centre[0]) ** 2 + (ys + 0.5 - centre[1]) ** 2 >= (radius - 1.5) ** 2
    )
    image[inside] = colour
    image[edge] = (255, 255, 255)
