"""A study's time left: the quiet-machine estimate first, the measured rate once chunks report.

Before any chunk has reported progress, all there is to go on is each chunk's estimated CPU
seconds (its kind's :class:`~neorl_torch.studies.arm_api.ChunkCost`, measured on a quiet 2-core
machine, one thread a chunk) and the plan that starts them costliest first; on a loaded machine
that estimate is low by the load's factor, so the runner says what it assumes and what the load
is (:func:`estimate_line`). Once chunks report game minutes done, :class:`StudyEta` measures how
fast the work really goes and its time left takes over from the estimate.

The measured rate weighs each chunk's progress by its estimated cost (a run-minute of DQN on
pixels costs a hundred of random's), so the rate holds across arms: work done is
``sum_j E_j * f_j`` estimated seconds (E_j the chunk's estimate, f_j its fraction of game minutes
done), the rate is that over the wall seconds since the study started, and the time left is

    max(work left / rate, largest chunk piece left / (rate / workers))

the second term because a chunk's rest runs on one worker, however many are free.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

#: Share of the study's estimated work that chunks must have reported before the measured rate
#: is trusted over the quiet-machine estimate (the first reports come after each chunk's setup).
MEASURED_AFTER = 0.01


def _duration(seconds: float) -> str:
    """``seconds`` for people: 40 s, 12 min, 2.5 h."""
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def estimate_line(seconds: float, workers: int, load: float | None, cores: int | None) -> str:
    """What the runner prints of its estimate: the figure, what it assumes, the load now.

    Args:
        seconds: estimated wall seconds of the chunks to run, on ``workers`` quiet cores.
        workers: worker processes (one core each).
        load: the 1-minute load average now (None where the system gives none).
        cores: the machine's cores (None if unknown).
    """
    text = (f"their work about {_duration(seconds)} on {workers} quiet core"
            f"{'s' if workers != 1 else ''} (the arms' chunk costs, measured on a quiet machine)")
    if load is not None and cores:
        text += f"; this machine's load is {load:.1f} on {cores} cores"
        if load > cores:
            text += f", so expect about {load / cores:.1f} times longer"
    return text + "; the progress bar's ETA follows the measured rate once chunks report"


class StudyEta:
    """Time left of a study's chunks, from their estimates and the progress they report.

    Args:
        estimates: chunk key -> (estimated CPU seconds, game minutes per run) of each chunk to run.
        workers: worker processes.
        estimated_wall: the plan's estimated wall seconds on quiet cores (shown until chunks
            report).
        start: the clock's reading when the chunks started (seconds; any monotonic clock).
    """

    def __init__(self, estimates: Mapping[str, tuple[float, float]], workers: int,
                 estimated_wall: float, start: float) -> None:
        self.estimates = dict(estimates)
        self.workers = max(1, workers)
        self.estimated_wall = estimated_wall
        self.start = start
        self.total = sum(seconds for seconds, _ in self.estimates.values())

    def _fractions(self, minutes_done: Mapping[str, float]) -> dict[str, float]:
        """Each chunk's fraction of its game minutes done, in [0, 1]."""
        return {key: min(1.0, max(0.0, minutes_done.get(key, 0.0) / minutes))
                if minutes > 0 else 1.0 for key, (_, minutes) in self.estimates.items()}

    def remaining(self, minutes_done: Mapping[str, float], now: float) -> tuple[float, bool]:
        """(seconds left, measured?) with ``minutes_done`` (chunk key -> game minutes per run).

        Measured once the chunks' reports cover :data:`MEASURED_AFTER` of the estimated work;
        until then the quiet-machine estimate less the time spent (never below zero).
        """
        elapsed = max(0.0, now - self.start)
        fractions = self._fractions(minutes_done)
        left = {key: seconds * (1.0 - fractions[key])
                for key, (seconds, _) in self.estimates.items()}
        done = self.total - sum(left.values())
        if self.total <= 0 or done < MEASURED_AFTER * self.total or elapsed <= 0:
            return max(0.0, self.estimated_wall - elapsed), False
        rate = done / elapsed  # estimated seconds of work per wall second
        seconds = max(sum(left.values()) / rate, max(left.values()) * self.workers / rate)
        return seconds, True

    def text(self, minutes_done: Mapping[str, float], now: float) -> str:
        """``ETA 12 min (measured)`` or ``ETA ~3 min (quiet-core estimate)``."""
        seconds, measured = self.remaining(minutes_done, now)
        if not math.isfinite(seconds):
            return "ETA ?"
        return f"ETA {_duration(seconds)} (measured)" if measured \
            else f"ETA ~{_duration(seconds)} (quiet-core estimate)"
