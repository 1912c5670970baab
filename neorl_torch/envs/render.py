"""Draw WaterWorld frames as RGB arrays with numpy; show them in a pygame window for humans.

Frames need numpy only. ``render_mode="human"`` needs pygame, which the ``render`` extra
installs (``pip install "neorl-torch[render]"``).
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

#: PLE's colours (RGB).
BACKGROUND = (255, 255, 255)
GREEN = (40, 140, 40)
RED = (150, 95, 95)
AGENT = (60, 60, 140)
WALL = (90, 90, 90)

#: The extra that provides pygame for ``render_mode="human"``.
HUMAN_EXTRA = "render"


def human_available() -> bool:
    """Whether pygame, which ``render_mode="human"`` needs, is installed."""
    return importlib.util.find_spec("pygame") is not None


def wall_width(size: int) -> int:
    """Width (image pixels) of the wall band drawn along the edges of a frame of side ``size``."""
    return max(1, size // 100)


def draw_walls(image: np.ndarray) -> np.ndarray:
    """Draw the arena's four walls as a band along the image's edges (in place; returned)."""
    w = wall_width(image.shape[0])
    image[:w] = WALL
    image[-w:] = WALL
    image[:, :w] = WALL
    image[:, -w:] = WALL
    return image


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
        ndarray, [size, size, 3] uint8: the image, rows are y; the walls are a grey band along the
        edges, under the discs (a disc against a wall covers it).
    """
    image = np.empty((size, size, 3), dtype=np.uint8)
    image[:] = BACKGROUND
    draw_walls(image)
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


class HumanWindow:
    """A pygame window that shows RGB frames at a given rate (``render_mode="human"``).

    Raises:
        gymnasium.error.DependencyNotInstalled: pygame is missing; the message names the extra.
    """

    def __init__(self) -> None:
        try:
            import pygame
        except ImportError as err:
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                f'render_mode="human" shows frames in a pygame window, and pygame is not '
                f'installed: pip install "neorl-torch[{HUMAN_EXTRA}]" (or pip install pygame); '
                f'render_mode="rgb_array" needs nothing more'
            ) from err
        self._pygame = pygame
        self._screen: Any = None
        self._clock: Any = None

    def show(self, frame: np.ndarray, fps: float) -> None:
        """Show ``frame`` ([H, W, 3] uint8) and wait so that frames come at ``fps``."""
        pygame = self._pygame
        if self._screen is None:
            pygame.init()
            pygame.display.init()
            pygame.display.set_caption("WaterWorld")
            self._screen = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        surface = pygame.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2)))
        self._screen.blit(surface, (0, 0))
        pygame.display.flip()
        self._clock.tick(fps)

    def close(self) -> None:
        """Close the window."""
        if self._screen is not None:
            self._pygame.display.quit()
            self._pygame.quit()
            self._screen = None
