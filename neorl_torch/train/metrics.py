"""Proficiency as the paper measures it: reward per 0.2 s bin, R/s, smoothing, intervals.

The measure (docs/design.md, "How proficiency is measured"): every run is one fresh agent in one
fresh world. The reward it receives is summed in consecutive bins of game time (the paper uses
0.2 s, which is 10 steps at 50 steps/s), divided by the bin length to give a reward rate in R/s,
averaged over runs, and smoothed for plotting with a zero-phase Butterworth low-pass filter. Each
arm is summarised by its final proficiency (per run, the mean rate over the last 10 % of the bins;
then the mean over runs with a 95 % Student-t interval) and by the game time at which the smoothed
mean curve first reaches 90 % of that final proficiency.

Everything here is plain numpy and scipy; arrays may be numpy arrays, anything ``np.asarray``
accepts, or torch tensors (moved to the CPU and detached). Shapes use R for runs, T for game steps
and ``nbins`` for bins.

Examples:
    >>> import numpy as np
    >>> rewards = np.zeros((2, 25))
    >>> rewards[0, 3] = 1.0
    >>> rewards[1, 12] = -1.0
    >>> binned = bin_rewards(rewards, steps_per_bin=10)  # the 5 tail steps are dropped
    >>> binned.tolist()
    [[1.0, 0.0], [0.0, -1.0]]
    >>> reward_rate(binned, bin_seconds=0.2).tolist()
    [[5.0, 0.0], [0.0, -5.0]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from neorl_torch.train.clock import BIN_SECONDS  # the paper's 0.2 s bins, defined there

#: Default Butterworth cutoff (cycles per game-minute). With the default order 2, run forwards and
#: backwards (so the gain is squared), a fluctuation with a period of 2 minutes keeps 94 % of its
#: amplitude, one of 1 minute half of it, one of 30 s 6 %: trends over about half a minute to a
#: minute and slower are shown, the bin-to-bin noise of catching single creeps is removed.
DEFAULT_CUTOFF_PER_MINUTE = 1.0
#: Default Butterworth order (before the forward-backward pass doubles it).
DEFAULT_ORDER = 2


# ----------------------------------------------------------------------------------------------
# Input checks (each error names the parameter, its value and what is allowed)
# ----------------------------------------------------------------------------------------------


def _as_array(value: Any, name: str) -> np.ndarray:
    """Returns ``value`` as a float64 numpy array (torch tensors are detached and moved to CPU)."""
    if hasattr(value, "detach") and hasattr(value, "cpu"):  # torch tensor; torch is not imported
        value = value.detach().cpu().numpy()
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"{name} must be an array of real numbers, got {name} of type {type(value).__name__}"
        ) from error
    return array


def _check_finite(array: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise ValueError(
            f"{name} must contain only finite numbers, got {bad} NaN or infinite value(s) "
            f"in {name} of shape {array.shape}"
        )


def _is_finite_number(value: Any) -> bool:
    return (
        not isinstance(value, bool)
        and isinstance(value, (int, float, np.integer, np.floating))
        and math.isfinite(value)
    )


def _check_positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {name}={value!r}")
    return int(value)


def _check_positive_float(value: Any, name: str) -> float:
    if not _is_finite_number(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {name}={value!r}")
    return float(value)


def _check_fraction(value: Any, name: str, *, allow_one: bool) -> float:
    upper = "1]" if allow_one else "1)"
    if not _is_finite_number(value) or not (0 < value and (value <= 1 if allow_one else value < 1)):
        raise ValueError(f"{name} must be a number in (0, {upper}, got {name}={value!r}")
    return float(value)


def _rewards_2d(value: Any, name: str, what: str) -> np.ndarray:
    """Returns ``value`` as a finite [R, n] array, dropping a trailing 1 (torchrl's reward)."""
    array = _as_array(value, name)
    if array.ndim == 3 and array.shape[-1] == 1:  # torchrl's reward spec has a trailing 1
        array = array[..., 0]
    if array.ndim != 2:
        raise ValueError(
            f"{name} must be a 2-D array [R, {what}] (or [R, {what}, 1]), "
            f"got {name} of shape {array.shape}"
        )
    _check_finite(array, name)
    return array


# ----------------------------------------------------------------------------------------------
# Bins and reward rates
# ----------------------------------------------------------------------------------------------


def steps_per_bin_for(bin_seconds: float = BIN_SECONDS, dt: float = 0.02) -> int:
    """Number of game steps in one bin.

    Args:
        bin_seconds (float): bin length in game seconds. Defaults to the paper's 0.2 s.
        dt (float): game seconds per step. Defaults to WaterWorld's 0.02 s (50 steps/s).

    Returns:
        int: ``bin_seconds / dt``, which must be a whole number of steps (within 1e-9).

    Raises:
        ValueError: if either argument is not a positive finite number, or a bin is not a whole
            number of steps.

    Examples:
        >>> steps_per_bin_for(0.2, 0.02)
        10
    """
    bin_seconds = _check_positive_float(bin_seconds, "bin_seconds")
    dt = _check_positive_float(dt, "dt")
    ratio = bin_seconds / dt
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f"bin_seconds must be a whole positive number of steps of dt={dt!r} game seconds, "
            f"got bin_seconds={bin_seconds!r} ({ratio!r} steps)"
        )
    return steps


def bin_rewards(rewards: Any, steps_per_bin: int) -> np.ndarray:
    """Sums per-step rewards into consecutive bins of ``steps_per_bin`` game steps.

    Bin ``j`` holds the steps ``[j * steps_per_bin, (j + 1) * steps_per_bin)``. An incomplete bin
    at the end (the last ``T % steps_per_bin`` steps) is dropped, so every bin covers the same game
    time and its rate is comparable with the others.

    Args:
        rewards (array, [R, T] or [R, T, 1]): reward of each of R runs at each of T game steps.
        steps_per_bin (int): game steps per bin (the paper: 10 steps = 0.2 s at 50 steps/s).

    Returns:
        np.ndarray (float64, [R, T // steps_per_bin]): summed reward per bin (R per bin).

    Raises:
        ValueError: if ``rewards`` is not [R, T] of finite numbers or ``steps_per_bin`` is not a
            positive integer.
    """
    steps_per_bin = _check_positive_int(steps_per_bin, "steps_per_bin")
    array = _rewards_2d(rewards, "rewards", "T")
    num_runs, num_steps = array.shape
    nbins = num_steps // steps_per_bin
    complete = array[:, : nbins * steps_per_bin]
    return complete.reshape(num_runs, nbins, steps_per_bin).sum(axis=-1)


class RewardBinner:
    """Streams per-step rewards into bins, one chunk at a time, as a collector delivers them.

    Chunks may have any length and need not line up with the bins: the steps of a bin that is not
    complete yet are carried over to the next chunk. After any sequence of chunks, :attr:`bins`
    equals ``bin_rewards`` of their concatenation (steps of the incomplete bin are held back until
    it completes).

    Args:
        num_runs (int): R, the number of runs (rows) in every chunk.
        steps_per_bin (int): game steps per bin (the paper: 10 steps = 0.2 s at 50 steps/s).

    Raises:
        ValueError: if either argument is not a positive integer.

    Examples:
        >>> import numpy as np
        >>> binner = RewardBinner(num_runs=1, steps_per_bin=4)
        >>> binner.update(np.ones((1, 3))).shape  # 3 steps: no bin is complete yet
        (1, 0)
        >>> binner.update(np.ones((1, 6))).tolist()  # 9 steps: two bins, 1 step pending
        [[4.0, 4.0]]
        >>> binner.num_bins, binner.pending_steps
        (2, 1)
    """

    def __init__(self, num_runs: int, steps_per_bin: int) -> None:
        self.num_runs = _check_positive_int(num_runs, "num_runs")
        self.steps_per_bin = _check_positive_int(steps_per_bin, "steps_per_bin")
        self.reset()

    def reset(self) -> None:
        """Forgets every bin and the pending steps."""
        self._chunks: list[np.ndarray] = []  # completed bins, each [R, k]
        self._bins_cache: np.ndarray | None = np.zeros((self.num_runs, 0))
        self._partial = np.zeros(self.num_runs)  # [R] reward summed over the pending steps
        self._pending = 0  # steps in the incomplete bin, in [0, steps_per_bin)
        self._num_bins = 0

    @property
    def pending_steps(self) -> int:
        """int: steps received that belong to the bin not complete yet."""
        return self._pending

    @property
    def num_bins(self) -> int:
        """int: number of complete bins so far."""
        return self._num_bins

    @property
    def num_steps(self) -> int:
        """int: number of steps received so far (binned and pending)."""
        return self._num_bins * self.steps_per_bin + self._pending

    @property
    def bins(self) -> np.ndarray:
        """np.ndarray (float64, [R, num_bins], read-only): summed reward of every complete bin."""
        if self._bins_cache is None:
            self._bins_cache = np.concatenate(self._chunks, axis=1)
            self._bins_cache.flags.writeable = False  # shared with the caller: read-only
            self._chunks = [self._bins_cache]
        return self._bins_cache

    def state_dict(self) -> dict[str, Any]:
        """The binner's state (bins, pending partial sum and steps), for checkpoints."""
        return {"bins": self.bins.copy(), "partial": self._partial.copy(), "pending": self._pending}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`, so later chunks bin exactly as without the interruption."""
        bins = np.asarray(state["bins"], dtype=np.float64)
        if bins.ndim != 2 or bins.shape[0] != self.num_runs:
            raise ValueError(
                f"binner state must hold bins [R={self.num_runs}, nbins], got {bins.shape}"
            )
        self.reset()
        if bins.shape[1]:
            self._chunks = [bins.copy()]
            self._bins_cache = None
            self._num_bins = bins.shape[1]
        self._partial = np.asarray(state["partial"], dtype=np.float64).copy()
        self._pending = int(state["pending"])

    def update(self, rewards: Any) -> np.ndarray:
        """Adds a chunk of per-step rewards and returns the bins it completed.

        Args:
            rewards (array, [R, t] or [R, t, 1]): reward of each run at each of the next t game
                steps; t may be any length, 0 included. For a single step pass shape [R, 1].

        Returns:
            np.ndarray (float64, [R, k]): the k bins this chunk completed (k may be 0), in order.
            They are also appended to :attr:`bins`.

        Raises:
            ValueError: if ``rewards`` is not [R, t] of finite numbers with R = ``num_runs``.
        """
        chunk = _rewards_2d(rewards, "rewards", "t")
        if chunk.shape[0] != self.num_runs:
            raise ValueError(
                f"rewards must have num_runs={self.num_runs} rows [R, t], "
                f"got rewards of shape {chunk.shape}"
            )
        size = self.steps_per_bin
        completed = []
        # Fill the pending bin first.
        need = size - self._pending
        head = chunk[:, :need]
        self._partial = self._partial + head.sum(axis=1)
        self._pending += head.shape[1]
        rest = chunk[:, head.shape[1] :]
        if self._pending == size:
            completed.append(self._partial[:, None])
            # Whole bins inside the chunk, then the new pending tail.
            nfull = rest.shape[1] // size
            if nfull:
                full = rest[:, : nfull * size].reshape(self.num_runs, nfull, size).sum(axis=-1)
                completed.append(full)
            tail = rest[:, nfull * size :]
            self._partial = tail.sum(axis=1)
            self._pending = tail.shape[1]
        new_bins = np.concatenate(completed, axis=1) if completed else np.zeros((self.num_runs, 0))
        if new_bins.shape[1]:
            self._chunks.append(new_bins)
            self._bins_cache = None
            self._num_bins += new_bins.shape[1]
        return new_bins


def reward_rate(binned: Any, bin_seconds: float = BIN_SECONDS) -> np.ndarray:
    """Converts summed reward per bin into a reward rate.

    Args:
        binned (array, any shape): summed reward per bin (R), e.g. [R, nbins] from
            :func:`bin_rewards`.
        bin_seconds (float): game seconds per bin. Defaults to the paper's 0.2 s.

    Returns:
        np.ndarray (float64, same shape): reward rate in R/s, ``binned / bin_seconds``.

    Raises:
        ValueError: if ``bin_seconds`` is not a positive finite number.
    """
    bin_seconds = _check_positive_float(bin_seconds, "bin_seconds")
    return _as_array(binned, "binned") / bin_seconds


def bin_minutes(nbins: int, bin_seconds: float = BIN_SECONDS) -> np.ndarray:
    """Game time of each bin's centre, in minutes since the agent was created.

    The x-axis of every proficiency plot, and the clock :func:`time_to_fraction` reads.

    Args:
        nbins (int): number of bins (0 allowed).
        bin_seconds (float): game seconds per bin. Defaults to the paper's 0.2 s.

    Returns:
        np.ndarray (float64, [nbins]): ``(j + 0.5) * bin_seconds / 60`` for bin j (game minutes).

    Raises:
        ValueError: if ``nbins`` is negative or not an integer, or ``bin_seconds`` is not positive.
    """
    if isinstance(nbins, bool) or not isinstance(nbins, (int, np.integer)) or nbins < 0:
        raise ValueError(f"nbins must be a non-negative integer, got nbins={nbins!r}")
    bin_seconds = _check_positive_float(bin_seconds, "bin_seconds")
    return (np.arange(int(nbins)) + 0.5) * (bin_seconds / 60.0)


# ----------------------------------------------------------------------------------------------
# Smoothing
# ----------------------------------------------------------------------------------------------


def nyquist_fraction(cutoff_per_minute: float, bin_seconds: float = BIN_SECONDS) -> float:
    """Converts a cutoff in cycles per game-minute into a fraction of the Nyquist rate.

    One bin every ``bin_seconds`` samples the curve at ``60 / bin_seconds`` bins per game-minute;
    the Nyquist rate is half of that (150 cycles per minute for 0.2 s bins).

    Args:
        cutoff_per_minute (float): cutoff frequency in cycles per game-minute.
        bin_seconds (float): game seconds per bin. Defaults to the paper's 0.2 s.

    Returns:
        float: ``cutoff_per_minute / (30 / bin_seconds)``, in (0, 1).

    Raises:
        ValueError: if an argument is not a positive finite number, or the cutoff is not below the
            Nyquist rate.

    Examples:
        >>> nyquist_fraction(1.5, 0.2)
        0.01
    """
    cutoff_per_minute = _check_positive_float(cutoff_per_minute, "cutoff_per_minute")
    bin_seconds = _check_positive_float(bin_seconds, "bin_seconds")
    nyquist_per_minute = 30.0 / bin_seconds
    if cutoff_per_minute >= nyquist_per_minute:
        raise ValueError(
            f"cutoff_per_minute must be below the Nyquist rate of {nyquist_per_minute:g} cycles "
            f"per game-minute for bin_seconds={bin_seconds!r}, "
            f"got cutoff_per_minute={cutoff_per_minute!r}"
        )
    return cutoff_per_minute / nyquist_per_minute


def butterworth_smooth(
    curve: Any,
    cutoff: float | None = None,
    *,
    cutoff_per_minute: float | None = None,
    bin_seconds: float = BIN_SECONDS,
    order: int = DEFAULT_ORDER,
) -> np.ndarray:
    """Zero-phase Butterworth low-pass of a curve of bins, along its last axis.

    The cutoff is given one of two ways, not both:

    * ``cutoff``: a fraction of the Nyquist rate, in (0, 1), as ``scipy.signal.butter`` takes it;
    * ``cutoff_per_minute``: cycles per game-minute, converted with ``bin_seconds`` (see
      :func:`nyquist_fraction`).

    With neither, the cutoff is :data:`DEFAULT_CUTOFF_PER_MINUTE` (1 cycle per game-minute) at
    ``bin_seconds``. The filter (``scipy.signal.butter(order, ..., output="sos")``) runs forwards
    and backwards (``sosfiltfilt``), so the curve is not delayed and the gain is squared: half the
    amplitude at the cutoff.

    Ends: the curve is first extended at each end by its mirror image (``np.pad`` mode
    ``"symmetric"``, repeated as often as needed) over about three filter time constants
    (``ceil(3 / fraction of Nyquist)`` bins, at least scipy's own ``3 * (2 * sections + 1)``),
    then filtered (with no further padding), then cut back. Mirroring keeps the
    level at each end a local average, where scipy's default odd extension would pin the end of
    the curve to its last, noisy, bin. Because the mirror may repeat, any length works: a curve
    shorter than the filter's reach is not an error, it comes out close to its own mean. An empty
    curve comes back empty. A constant curve comes back constant.

    Args:
        curve (array, [..., nbins]): values per bin (typically R/s), smoothed along the last axis;
            leading axes (e.g. runs) are smoothed independently. Must be finite.
        cutoff (float, optional): cutoff as a fraction of the Nyquist rate, in (0, 1).
        cutoff_per_minute (float, optional): cutoff in cycles per game-minute.
        bin_seconds (float): game seconds per bin, used with ``cutoff_per_minute`` or the
            default. Defaults to the paper's 0.2 s.
        order (int): Butterworth order before the forward-backward pass. Defaults to 2.

    Returns:
        np.ndarray (float64, same shape as ``curve``): the smoothed curve.

    Raises:
        ValueError: if both cutoffs are given, a cutoff is out of range, ``order`` is not a
            positive integer, or ``curve`` is not a finite array with at least one axis.

    Examples:
        >>> import numpy as np
        >>> smooth = butterworth_smooth(np.full(1000, 0.5))  # 1 cycle/min at 0.2 s bins
        >>> bool(np.allclose(smooth, 0.5))
        True
    """
    from scipy.signal import butter, sosfiltfilt

    order = _check_positive_int(order, "order")
    if cutoff is not None and cutoff_per_minute is not None:
        raise ValueError(
            "cutoff (fraction of Nyquist) and cutoff_per_minute (cycles per game-minute) are two "
            f"ways to give the same cutoff, give at most one, got cutoff={cutoff!r} and "
            f"cutoff_per_minute={cutoff_per_minute!r}"
        )
    if cutoff is not None:
        wn = _check_fraction(cutoff, "cutoff", allow_one=False)
    else:
        per_minute = DEFAULT_CUTOFF_PER_MINUTE if cutoff_per_minute is None else cutoff_per_minute
        wn = nyquist_fraction(per_minute, bin_seconds)

    array = _as_array(curve, "curve")
    if array.ndim == 0:
        raise ValueError(f"curve must have at least one axis [..., nbins], got curve={curve!r}")
    _check_finite(array, "curve")
    nbins = array.shape[-1]
    if nbins == 0:
        return array.copy()

    sos = butter(order, wn, btype="low", output="sos")
    pad = max(math.ceil(3.0 / wn), 3 * (2 * len(sos) + 1))
    widths = [(0, 0)] * (array.ndim - 1) + [(pad, pad)]
    padded = np.pad(array, widths, mode="symmetric")
    smoothed = sosfiltfilt(sos, padded, axis=-1, padlen=0)
    return np.ascontiguousarray(smoothed[..., pad : pad + nbins])


# ----------------------------------------------------------------------------------------------
# Statistics over runs
# ----------------------------------------------------------------------------------------------


class MeanInterval(NamedTuple):
    """Mean over runs and the half-width of its confidence interval (unpacks as a pair)."""

    mean: Any
    """float or np.ndarray [...]: mean over runs."""
    half_width: Any
    """float or np.ndarray [...]: half-width of the interval; NaN for a single run."""


def mean_interval(values: Any, confidence: float = 0.95) -> MeanInterval:
    """Mean over runs (axis 0) and the half-width of the Student-t confidence interval of the mean.

    ``half_width = t.ppf((1 + confidence) / 2, R - 1) * std(ddof=1) / sqrt(R)``. With a single run
    there is no estimate of the spread, and the half-width is NaN (not infinite): it is undefined,
    and a NaN makes plots leave the band out instead of drawing one that fills the axes.

    Args:
        values (array, [R] or [R, ...]): one value (or curve) per run; must be finite.
        confidence (float): confidence level, in (0, 1). Defaults to 0.95.

    Returns:
        MeanInterval: ``(mean, half_width)``, floats for [R] input, arrays of shape ``[...]``
        otherwise.

    Raises:
        ValueError: if ``values`` has no runs, is not finite, or ``confidence`` is not in (0, 1).

    Examples:
        >>> mean, half = mean_interval([1.0, 2.0, 3.0])
        >>> mean, round(half, 4)
        (2.0, 2.4841)
    """
    from scipy.stats import t

    confidence = _check_fraction(confidence, "confidence", allow_one=False)
    array = _as_array(values, "values")
    if array.ndim == 0 or array.shape[0] == 0:
        raise ValueError(
            f"values must have at least one run along axis 0 [R, ...], got values of shape "
            f"{array.shape}"
        )
    _check_finite(array, "values")
    num_runs = array.shape[0]
    mean = array.mean(axis=0)
    if num_runs == 1:
        half = np.full(mean.shape, np.nan)
    else:
        sem = array.std(axis=0, ddof=1) / math.sqrt(num_runs)
        half = t.ppf(0.5 + confidence / 2.0, num_runs - 1) * sem
    if array.ndim == 1:
        return MeanInterval(float(mean), float(half))
    return MeanInterval(mean, np.asarray(half, dtype=np.float64))


def window_rate(
    rate_per_run: Any, start_minute: float, end_minute: float, bin_seconds: float = BIN_SECONDS
) -> np.ndarray:
    """Per run, the mean reward rate over the game-time window [start_minute, end_minute).

    A bin belongs to the window when it starts at or after ``start_minute`` and ends at or before
    ``end_minute`` (minutes 10 to 15 at 0.2 s bins are bins 3000 to 4499).

    Args:
        rate_per_run (array, [R, nbins]): reward rate (R/s) per run and bin.
        start_minute (float): start of the window in game minutes, >= 0.
        end_minute (float): end of the window in game minutes, > start and at most the runs'
            length.
        bin_seconds (float): game seconds per bin. Defaults to the paper's 0.2 s.

    Returns:
        np.ndarray (float64, [R]): mean R/s of each run over the window.

    Raises:
        ValueError: if the window is empty, reversed or longer than the runs.

    Examples:
        >>> window_rate([[0.0, 5.0, 5.0, 0.0]], 0.2 / 60, 0.6 / 60).tolist()
        [5.0]
    """
    bin_seconds = _check_positive_float(bin_seconds, "bin_seconds")
    rates = _rewards_2d(rate_per_run, "rate_per_run", "nbins")
    length = rates.shape[1] * bin_seconds / 60.0
    if not (_is_finite_number(start_minute) and _is_finite_number(end_minute)):
        raise ValueError(
            f"window must be two finite numbers of game minutes, got {start_minute!r}-"
            f"{end_minute!r}"
        )
    first = math.ceil(round(start_minute * 60.0 / bin_seconds, 9))
    stop = math.floor(round(end_minute * 60.0 / bin_seconds, 9))
    if not (0 <= start_minute < end_minute <= length + 1e-9) or stop <= first:
        raise ValueError(
            f"window must satisfy 0 <= start < end <= {length:g} game minutes (the runs' "
            f"length) and hold at least one {bin_seconds:g} s bin, got {start_minute:g}-"
            f"{end_minute:g}"
        )
    return rates[:, first:stop].mean(axis=1)


def _tail_bins(nbins: int, fraction: float) -> int:
    """Number of bins in the last ``fraction`` of ``nbins`` bins: rounded up, at least 1."""
    # round() first so that 0.1 * 4500 = 450.00000000000006 does not become 451.
    return min(nbins, max(1, math.ceil(round(fraction * nbins, 9))))


class FinalProficiency(NamedTuple):
    """Final proficiency per run, and its mean over runs with a confidence interval."""

    per_run: np.ndarray
    """np.ndarray (float64, [R]): mean reward rate over the last bins of each run (R/s)."""
    mean: float
    """float: mean over runs (R/s)."""
    half_width: float
    """float: half-width of the confidence interval of the mean (R/s); NaN for one run."""
    num_bins: int
    """int: number of final bins averaged per run."""


def final_proficiency(
    rate_per_run: Any, fraction: float = 0.1, confidence: float = 0.95
) -> FinalProficiency:
    """Per run, the mean reward rate over the last ``fraction`` of its bins.

    The number of final bins is ``ceil(fraction * nbins)``, at least 1 (450 of 4500 bins for a
    15-minute run in 0.2 s bins).

    Args:
        rate_per_run (array, [R, nbins]): reward rate (R/s) per run and bin, from
            :func:`reward_rate`.
        fraction (float): final share of the run to average, in (0, 1]. Defaults to 0.1.
        confidence (float): confidence level of the interval over runs, in (0, 1). Defaults to 0.95.

    Returns:
        FinalProficiency: ``per_run`` [R], its ``mean`` and ``half_width`` (see
        :func:`mean_interval`), and ``num_bins``.

    Raises:
        ValueError: if ``rate_per_run`` is not a finite [R, nbins] array with R >= 1 and
            nbins >= 1, or ``fraction`` or ``confidence`` are out of range.
    """
    fraction = _check_fraction(fraction, "fraction", allow_one=True)
    rates = _as_array(rate_per_run, "rate_per_run")
    if rates.ndim != 2 or rates.shape[0] == 0 or rates.shape[1] == 0:
        raise ValueError(
            "rate_per_run must be a 2-D array [R, nbins] with at least one run and one bin, "
            f"got rate_per_run of shape {rates.shape}"
        )
    _check_finite(rates, "rate_per_run")
    num_bins = _tail_bins(rates.shape[1], fraction)
    per_run = rates[:, -num_bins:].mean(axis=1)
    mean, half = mean_interval(per_run, confidence)
    return FinalProficiency(per_run, mean, half, num_bins)


def time_to_fraction(
    curve: Any,
    bin_seconds: float = BIN_SECONDS,
    fraction: float = 0.9,
    *,
    final: float | None = None,
    final_fraction: float = 0.1,
    smoothing: float | None = DEFAULT_CUTOFF_PER_MINUTE,
    order: int = DEFAULT_ORDER,
) -> float:
    """Game time at which the smoothed mean curve first reaches ``fraction`` of final proficiency.

    The threshold is ``fraction * final``, where ``final`` is by default the mean of the raw
    (unsmoothed) curve over its last ``final_fraction`` of bins, which for a mean over runs equals
    the mean of the runs' final proficiencies. The curve is smoothed as in
    :func:`butterworth_smooth` (unless ``smoothing`` is None), and the answer is the centre of the
    first bin whose smoothed value is at least the threshold, in game minutes since the agent was
    created (see :func:`bin_minutes`).

    The answer is NaN when there is nothing to time:

    * the final proficiency is zero or negative (an agent that ends no better than doing nothing
      has no progress of which 90 % could be reached, and a negative threshold would be met by
      any curve that starts at 0);
    * the smoothed curve never reaches the threshold (possible when ``final`` is given, or
      smoothing flattens a late jump).

    Args:
        curve (array, [nbins]): mean reward rate over runs per bin (R/s), not smoothed.
        bin_seconds (float): game seconds per bin. Defaults to the paper's 0.2 s.
        fraction (float): share of the final proficiency to reach, in (0, 1]. Defaults to 0.9.
        final (float, optional): final proficiency (R/s) to use instead of the curve's tail mean.
        final_fraction (float): final share of the run that defines the final proficiency when
            ``final`` is None, in (0, 1]. Defaults to 0.1.
        smoothing (float, optional): Butterworth cutoff in cycles per game-minute, None for the
            raw curve. Defaults to :data:`DEFAULT_CUTOFF_PER_MINUTE`.
        order (int): Butterworth order. Defaults to 2.

    Returns:
        float: game minutes, or NaN as described above.

    Raises:
        ValueError: if ``curve`` is not a finite 1-D array with at least one bin, ``final`` is not
            finite, or another argument is out of range.
    """
    bin_seconds = _check_positive_float(bin_seconds, "bin_seconds")
    fraction = _check_fraction(fraction, "fraction", allow_one=True)
    final_fraction = _check_fraction(final_fraction, "final_fraction", allow_one=True)
    array = _as_array(curve, "curve")
    if array.ndim != 1 or array.shape[0] == 0:
        raise ValueError(
            "curve must be a 1-D array [nbins] with at least one bin (the mean over runs), "
            f"got curve of shape {array.shape}"
        )
    _check_finite(array, "curve")
    if final is None:
        final = float(array[-_tail_bins(array.shape[0], final_fraction) :].mean())
    elif not _is_finite_number(final):
        raise ValueError(f"final must be a finite number (R/s) or None, got final={final!r}")
    if final <= 0:
        return math.nan
    if smoothing is not None:
        array = butterworth_smooth(
            array, cutoff_per_minute=smoothing, bin_seconds=bin_seconds, order=order
        )
    reached = np.flatnonzero(array >= fraction * final)
    if reached.size == 0:
        return math.nan
    return float((reached[0] + 0.5) * bin_seconds / 60.0)


# ----------------------------------------------------------------------------------------------
# Summary of one arm
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ProficiencySummary:
    """Summary of one arm of a study (all rates in R/s, all times in game minutes)."""

    final_mean: float
    """mean over runs of the final proficiency (R/s)"""
    final_half_width: float
    """half-width of the confidence interval of final_mean (R/s); NaN for one run"""
    minutes_to_fraction: float
    """game minutes until the smoothed mean curve reaches fraction * final_mean; NaN if never"""
    num_runs: int
    """number of runs R"""
    minutes: float
    """game minutes covered by the bins of each run"""
    fraction: float = 0.9
    """share of the final proficiency that time_to_fraction times"""
    confidence: float = 0.95
    """confidence level of the interval"""


def summarize(
    binned_rewards_per_run: Any,
    bin_seconds: float = BIN_SECONDS,
    *,
    final_fraction: float = 0.1,
    fraction: float = 0.9,
    confidence: float = 0.95,
    smoothing: float | None = DEFAULT_CUTOFF_PER_MINUTE,
    order: int = DEFAULT_ORDER,
) -> ProficiencySummary:
    """Summarises one arm: final proficiency with its interval, and time to reach 90 % of it.

    Args:
        binned_rewards_per_run (array, [R, nbins]): summed reward per bin and run, from
            :func:`bin_rewards` or :class:`RewardBinner` (not yet divided by ``bin_seconds``).
        bin_seconds (float): game seconds per bin. Defaults to the paper's 0.2 s.
        final_fraction (float): final share of each run that defines its final proficiency, in
            (0, 1]. Defaults to 0.1.
        fraction (float): share of the final proficiency to time, in (0, 1]. Defaults to 0.9.
        confidence (float): confidence level of the interval over runs, in (0, 1).
            Defaults to 0.95.
        smoothing (float, optional): Butterworth cutoff (cycles per game-minute) of the mean curve
            for the time to ``fraction``; None for the raw curve. Defaults to 1.
        order (int): Butterworth order. Defaults to 2.

    Returns:
        ProficiencySummary: the summary.

    Raises:
        ValueError: if ``binned_rewards_per_run`` is not a finite [R, nbins] array with R >= 1 and
            nbins >= 1, or another argument is out of range.

    Examples:
        >>> import numpy as np
        >>> binned = np.tile([0.0, 0.2], (3, 150))  # 3 runs, 1 game minute, 0.5 R/s throughout
        >>> s = summarize(binned, bin_seconds=0.2)
        >>> round(s.final_mean, 6), s.num_runs, s.minutes
        (0.5, 3, 1.0)
    """
    rates = reward_rate(binned_rewards_per_run, bin_seconds)
    if rates.ndim != 2 or rates.shape[0] == 0 or rates.shape[1] == 0:
        raise ValueError(
            "binned_rewards_per_run must be a 2-D array [R, nbins] with at least one run and one "
            f"bin, got binned_rewards_per_run of shape {rates.shape}"
        )
    _check_finite(rates, "binned_rewards_per_run")
    final = final_proficiency(rates, final_fraction, confidence)
    minutes_to = time_to_fraction(
        rates.mean(axis=0),
        bin_seconds,
        fraction,
        final=final.mean,
        smoothing=smoothing,
        order=order,
    )
    return ProficiencySummary(
        final_mean=final.mean,
        final_half_width=final.half_width,
        minutes_to_fraction=minutes_to,
        num_runs=rates.shape[0],
        minutes=rates.shape[1] * bin_seconds / 60.0,
        fraction=fraction,
        confidence=confidence,
    )


__all__ = [
    "BIN_SECONDS",
    "DEFAULT_CUTOFF_PER_MINUTE",
    "DEFAULT_ORDER",
    "FinalProficiency",
    "MeanInterval",
    "ProficiencySummary",
    "RewardBinner",
    "bin_minutes",
    "bin_rewards",
    "butterworth_smooth",
    "final_proficiency",
    "mean_interval",
    "nyquist_fraction",
    "reward_rate",
    "steps_per_bin_for",
    "summarize",
    "time_to_fraction",
    "window_rate",
]
