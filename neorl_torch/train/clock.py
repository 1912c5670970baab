"""The game clock of a run: game steps per collector batch and per run, in whole batches.

Every learner collects in batches of ``batch_seconds`` of game time (:data:`BATCH_SECONDS`,
0.2 s, by default) and runs for ``minutes`` of game time rounded up to whole batches; this is the
one place that rounds, and the one place that defines the 0.2 s of a batch and of a reward bin.
"""

from __future__ import annotations

import math

#: Game seconds per reward bin: the paper's 0.2 s (10 steps at 50 steps per second). Every
#: proficiency figure, run file and table bins the reward so.
BIN_SECONDS = 0.2

#: Game seconds per collector batch of every learner (the default of the neoRL configs'
#: ``batch_seconds``, and the batch of every baseline, of ``eval`` and of ``watch``): one bin.
BATCH_SECONDS = BIN_SECONDS


def steps_per_batch(batch_seconds: float, steps_per_second: int) -> int:
    """Game steps per collector batch (``batch_seconds`` should be a whole number of steps)."""
    return round(batch_seconds * steps_per_second)


def total_steps(minutes: float, steps_per_second: int, batch_steps: int) -> int:
    """Game steps of a run of ``minutes`` game minutes, rounded up to whole batches (>= 1)."""
    steps = minutes * 60 * steps_per_second
    return max(1, math.ceil(steps / batch_steps - 1e-9)) * batch_steps
