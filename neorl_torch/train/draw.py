"""Pictures for people: value maps with a colour bar, rings and discs, text, panels side by side.

Plain numpy (and matplotlib's colour maps, Pillow's default font for labels); every function
returns RGB ``uint8`` arrays ``[H, W, 3]``. Used for TensorBoard images and for
``neorl-torch watch`` videos.
"""

from __future__ import annotations

import numpy as np

from neorl_torch.envs import render

#: Colour of panel labels.
INK = (20, 20, 20)


def value_map_image(
    values: np.ndarray,
    creep_position: np.ndarray | None,
    creep_kind: np.ndarray | None,
    agent_position: np.ndarray,
    world_size: float,
    size: int = 200,
    colour_bar: bool = True,
) -> np.ndarray:
    """A value map as an RGB image, creeps and agent drawn on top, with a labelled colour bar.

    Args:
        values (ndarray, [G, G]): value per grid cell (rows y, columns x).
        creep_position (ndarray, [C, 2], optional): positions of the snapshot's creeps.
        creep_kind (ndarray, [C], optional): their kinds (0 green, otherwise red).
        agent_position (ndarray, [2]): where the agent was.
        world_size (float): W (px).
        size (int): side of the map (pixels).
        colour_bar (bool): add a viridis bar on the right, labelled with the lowest and
            highest value.

    Returns:
        ndarray, [size, size (+ bar), 3] uint8 (viridis: dark is low value, yellow high).
    """
    from matplotlib import colormaps

    v = np.asarray(values, dtype=np.float64)
    low, high = float(v.min()), float(v.max())
    span = high - low
    unit = (v - low) / span if span > 0 else np.zeros_like(v)
    grid = v.shape[0]
    rows = np.minimum((np.arange(size) * grid) // size, grid - 1)
    image = (colormaps["viridis"](unit[np.ix_(rows, rows)])[..., :3] * 255).astype(np.uint8)
    scale = size / world_size
    radius = 0.35 * world_size / grid + 2 / scale
    discs = []
    if creep_position is not None and creep_kind is not None:
        discs = [(p, render.GREEN if k == 0 else render.RED)
                 for p, k in zip(creep_position, creep_kind, strict=True)]
    for centre, colour in [*discs, (agent_position, render.AGENT)]:
        disc(image, np.asarray(centre) * scale, radius * scale, colour)
    if not colour_bar:
        return image
    return np.concatenate([image, colour_bar_image(size, low, high)], axis=1)


def colour_bar_image(height: int, low: float, high: float, width: int = 56) -> np.ndarray:
    """A vertical viridis bar (high on top) with its top and bottom values written beside it."""
    from matplotlib import colormaps

    bar = np.full((height, width, 3), 255, dtype=np.uint8)
    ramp = np.linspace(1.0, 0.0, height)
    strip = (colormaps["viridis"](ramp)[:, :3] * 255).astype(np.uint8)
    bar[:, 4:14] = strip[:, None, :]
    text(bar, f"{high:.3g}", (17, 1))
    text(bar, f"{low:.3g}", (17, height - 12))
    return bar


def disc(image: np.ndarray, centre: np.ndarray, radius: float,
         colour: tuple[int, int, int], edge: tuple[int, int, int] | None = (255, 255, 255)
         ) -> None:
    """Draw a filled disc (image pixels) with a 1.5 px edge, in place."""
    h, w = image.shape[:2]
    ys, xs = np.ogrid[:h, :w]
    d2 = (xs + 0.5 - centre[0]) ** 2 + (ys + 0.5 - centre[1]) ** 2
    inside = d2 <= radius**2
    image[inside] = colour
    if edge is not None:
        image[inside & (d2 >= (radius - 1.5) ** 2)] = edge


def ring(image: np.ndarray, centre: np.ndarray, radius: float, colour: tuple[int, int, int],
         width: float = 2.0) -> None:
    """Draw a circle (image pixels) of the given line width, in place."""
    h, w = image.shape[:2]
    ys, xs = np.ogrid[:h, :w]
    d = np.sqrt((xs + 0.5 - centre[0]) ** 2 + (ys + 0.5 - centre[1]) ** 2)
    image[np.abs(d - radius) <= width / 2] = colour


def scaled(image: np.ndarray, size: int) -> np.ndarray:
    """Nearest-neighbour resize of a square [H, H, 3] (or [H, H]) image to [size, size, ...]."""
    rows = np.minimum((np.arange(size) * image.shape[0]) // size, image.shape[0] - 1)
    cols = np.minimum((np.arange(size) * image.shape[1]) // size, image.shape[1] - 1)
    return image[np.ix_(rows, cols)]


def text(image: np.ndarray, words: str, at: tuple[int, int],
         colour: tuple[int, int, int] = INK) -> None:
    """Write ``words`` with Pillow's default bitmap font, top-left corner ``at`` (x, y)."""
    from PIL import Image, ImageDraw

    canvas = Image.fromarray(image)
    ImageDraw.Draw(canvas).text(at, words, fill=colour)
    image[:] = np.asarray(canvas)


def labelled(panel: np.ndarray, label: str, height: int = 16) -> np.ndarray:
    """A panel with a white strip above it holding ``label``."""
    strip = np.full((height, panel.shape[1], 3), 255, dtype=np.uint8)
    text(strip, label, (3, 2))
    return np.concatenate([strip, panel], axis=0)


def side_by_side(panels: list[np.ndarray], gap: int = 6) -> np.ndarray:
    """Panels in a row (tops aligned, white padding), ``gap`` white pixels between them."""
    height = max(p.shape[0] for p in panels)
    row = []
    for i, p in enumerate(panels):
        pad = np.full((height, p.shape[1], 3), 255, dtype=np.uint8)
        pad[: p.shape[0]] = p
        row.append(pad)
        if i < len(panels) - 1:
            row.append(np.full((height, gap, 3), 255, dtype=np.uint8))
    return np.concatenate(row, axis=1)
