"""Writing and reading videos (MP4 with imageio-ffmpeg, GIF with Pillow): the ``video`` extra.

``pip install "neorl-torch[video]"`` installs imageio and imageio-ffmpeg (which ships an ffmpeg
binary); GIFs need only imageio and Pillow (a matplotlib dependency).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from neorl_torch.config import ConfigError

#: File suffixes ``watch`` writes.
FORMATS = (".mp4", ".gif")


def _imageio(suffix: str) -> Any:
    try:
        import imageio
    except ImportError:
        raise ConfigError(
            f"writing {suffix} videos needs imageio: pip install 'neorl-torch[video]' (the video "
            f"extra: imageio and imageio-ffmpeg)"
        ) from None
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ConfigError(
                "writing .mp4 videos needs imageio-ffmpeg: pip install 'neorl-torch[video]' (the "
                "video extra), or write a .gif"
            ) from None
    return imageio


class VideoWriter:
    """Append RGB frames [H, W, 3] uint8 to an ``.mp4`` or ``.gif`` file.

    Frames are padded (white) to a multiple of 16 pixels for MP4 (the encoder's block size).

    Args:
        path: the file; its suffix picks the format.
        fps (float): frames per second of playback.
    """

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        self.suffix = self.path.suffix.lower()
        if self.suffix not in FORMATS:
            raise ConfigError(
                f"--out must end in {' or '.join(FORMATS)}, got {str(self.path)!r}"
            )
        if not (isinstance(fps, (int, float)) and fps > 0):
            raise ConfigError(f"fps must be a number > 0, got fps={fps!r}")
        imageio = _imageio(self.suffix)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.suffix == ".mp4":
            self._writer = imageio.get_writer(
                str(self.path), format="FFMPEG", fps=fps, macro_block_size=16, quality=8
            )
        else:
            self._writer = imageio.get_writer(
                str(self.path), format="GIF", duration=1000.0 / fps, loop=0
            )
        self.frames = 0

    def append(self, frame: np.ndarray) -> None:
        """Add one frame."""
        frame = np.asarray(frame, dtype=np.uint8)
        if self.suffix == ".mp4":
            h, w = frame.shape[:2]
            H, W = -(-h // 16) * 16, -(-w // 16) * 16
            if (H, W) != (h, w):
                padded = np.full((H, W, 3), 255, dtype=np.uint8)
                padded[:h, :w] = frame
                frame = padded
        self._writer.append_data(frame)
        self.frames += 1

    def close(self) -> None:
        """Finish the file."""
        self._writer.close()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def count_frames(path: str | Path) -> int:
    """Frames in a video file, read back from the file (decoding every frame)."""
    path = Path(path)
    imageio = _imageio(path.suffix.lower())
    if path.suffix.lower() == ".gif":
        from PIL import Image

        with Image.open(path) as image:
            return int(image.n_frames)
    with imageio.get_reader(str(path), format="FFMPEG") as reader:
        return sum(1 for _ in reader)
