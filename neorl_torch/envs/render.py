"""Draw WaterWorld frames as RGB arrays with numpy (no pygame, no display)."""

from __future__ import annotations

import numpy as np

#: PLE's colours (RGB).
BACKGROUND = (255, 255, 255)
GREEN = (40, 140, 40)
RED = (150, 95, 95)
AGENT = (60, 60, 140)


def draw_discs(
    size: int,
    scale: float,
    centres: np.ndarray,
    radius: float,
    colours: np.ndarray,
) -> np.ndarray:
    """Rasterise filled discs on a white square canvas.

    Args:
        size (int): canvas side (pixels of the image).
        scale (float): image pixels per world pixel.
        centres (ndarray, [K, 2]): disc centres (world px, x right, y down), drawn in order, so
            later discs cover earlier ones.
        radius (float): disc radius (world px).
        colours (ndarray, [K, 3] uint8): colour of each disc.

    Returns:
        ndarray, [size, size, 3] uint8: the image, rows are y.
    """
    image = np.empty((size, size, 3), dtype=np.uint8)
    image[:] = BACKGROUND
    # Pixel centres in world coordinates.
    coords = (np.arange(size) + 0.5) / scale
    r = radius
    for (cx, cy), colour in zip(centres, colours, strict=True):
        x0 = max(int((cx - r) * scale), 0)
        x1 = min(int((cx + r) * scale) + 1, size)
        y0 = max(int((cy - r) * scale), 0)
        y1 = min(int((cy + r) * scale) + 1, size)
        if x0 >= x1 or y0 >= y1:
            continue
        dx = coords[x0:x1][None, :] - cx
        dy = coords[y0:y1][:, None] - cy
        inside = dx * dx + dy * dy <= r * r
        image[y0:y1, x0:x1][inside] = colour
    return image
