"""The game clock of a run: game steps per collector batch and per run, in whole batches.

Every learner collects in batches of ``batch_seconds`` of game time (0.2 s by default) and runs
for ``minutes`` of game time rounded up to whole batches; this is the one place that rounds.
"""

from __future__ import annotations

import math


def steps_per_batch(batch_seconds: float, steps_per_second: int) -> int:
    """Game steps per collector batch (``batch_seconds`` should be a whole number of steps)."""
    return round(batch_seconds * steps_per_second)


def total_steps(minutes: float, steps_per_second: int, batch_steps: int) -> int:
    """Game steps of a run of ``minutes`` game minutes, rounded up to whole batches (>= 1)."""
    steps = minutes * 60 * steps_per_second
    return max(1, math.ceil(steps / batch_steps - 1e-9)) * batch_steps
