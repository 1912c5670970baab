"""Statistics over runs as the field reports them: IQM, probability of improvement, profiles.

Since Agarwal et al. (NeurIPS 2021, "Deep RL at the Edge of the Statistical Precipice") the field
reports the interquartile mean (IQM), the probability of improvement, performance profiles and
sample-efficiency curves, each with a stratified-bootstrap 95 % interval.

Scores are per-run numbers (a run's final R/s, or its mean R/s over a game-minute window), as a
1-D array ``[R]`` (one arm on one task) or a 2-D array ``[R, T]`` (R runs on each of T tasks).
*Stratified* bootstrap: every resample draws runs with replacement within each task (each column)
and within each arm independently, so every resample keeps the arm's runs per task; the interval
is the percentile interval of the statistic over the resamples (rliable's default too).

Library: scipy.stats (``bootstrap``, ``trim_mean``, ``mannwhitneyu``) and numpy, not rliable.
rliable 1.2.0 resolves with the pinned numpy 2.4.6 and scipy 1.17.1 but brings 9 packages more
(arch, statsmodels, pandas, seaborn, patsy, formulaic, ...), and as resolved (pandas 3.1.2,
arch 7.2.0; rliable caps arch below 8) ``import rliable.library`` fails inside arch
(``deprecate_kwarg() missing 1 required positional argument``); it imports only with pandas
pinned below 3. scipy is a dependency already, and ``scipy.stats.bootstrap`` resamples several
samples independently, which is exactly the stratified bootstrap. Checked against rliable
(pandas 2.3.3, in a scratch environment): the same IQM and probabilities of improvement,
intervals equal within bootstrap noise (docs/statistics.md).

Every function that resamples takes a ``numpy.random.Generator``; :func:`bootstrap_rng` derives
one from a seed and labels (an arm's name), so an arm's interval does not depend on which other
arms are in the table, and the same inputs give the same intervals.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Confidence level of every interval.
CONFIDENCE = 0.95
#: Bootstrap resamples of an IQM.
N_RESAMPLES = 10_000
#: Bootstrap resamples of a probability of improvement: fewer, since a table holds one per pair
#: of arms (0.23 s per pair of 20-run arms at 10 000 on one core; 276 pairs in a 24-arm grid).
IMPROVEMENT_RESAMPLES = 2_000
#: Bootstrap resamples of a band (a performance profile, a sample-efficiency curve): one
#: resample serves every point of the band.
BAND_RESAMPLES = 2_000
#: The seed the study tables and ``neorl-torch compare`` derive their bootstrap draws from.
BOOTSTRAP_SEED = 0
#: Arm kinds that do not learn (the floor and the ceiling): in no probability of improvement.
NON_LEARNING_KINDS = ("random", "chase")


@dataclass(frozen=True)
class Estimate:
    """A statistic and its bootstrap interval (NaN bounds where it has none: one run)."""

    value: float
    low: float
    high: float


def bootstrap_rng(seed: int, *labels: str) -> np.random.Generator:
    """A generator that draws only from ``seed`` and ``labels`` (e.g. arm names)."""
    key = tuple(zlib.crc32(label.encode()) for label in labels)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def _strata(scores: Any, name: str) -> list[np.ndarray]:
    """The scores of each task, [R] each; checked finite with at least one run."""
    array = np.asarray(scores, dtype=np.float64)
    if array.ndim not in (1, 2) or array.shape[0] == 0 or array.size == 0:
        raise ValueError(
            f"{name} must be a 1-D array [R] or a 2-D array [R, T] of per-run scores with at "
            f"least one run, got shape {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must hold only finite numbers, got NaN or inf")
    return [array] if array.ndim == 1 else [array[:, t] for t in range(array.shape[1])]


def _check_confidence(confidence: float) -> float:
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got confidence={confidence!r}")
    return float(confidence)


def _iqm(*strata: np.ndarray, axis: int = -1) -> np.ndarray:
    from scipy.stats import trim_mean

    # The runs of every task pooled: the mean of the middle 50 % of all runs x tasks.
    return trim_mean(np.concatenate(strata, axis=axis), 0.25, axis=axis)


def _percentile_interval(data: tuple[np.ndarray, ...], statistic: Any, rng: np.random.Generator,
                         confidence: float, n_resamples: int) -> tuple[Any, Any]:
    """scipy.stats.bootstrap's percentile interval; each sample in ``data`` is a stratum."""
    from scipy.stats import bootstrap

    # Resamples in batches of at most ~2 million values (a band over 160 game minutes of 100
    # runs would otherwise hold 2000 x 160 x 100 at once); the batches do not change the draws'
    # order, so the result is the same for any batch size.
    batch = max(1, min(n_resamples, 2_000_000 // sum(np.size(d) for d in data)))
    result = bootstrap(data, statistic, n_resamples=n_resamples, batch=batch, vectorized=True,
                       axis=0, confidence_level=_check_confidence(confidence),
                       method="percentile", rng=rng)
    return result.confidence_interval.low, result.confidence_interval.high


def interquartile_mean(scores: Any) -> float:
    """The mean of the middle 50 % of the scores (25 % trimmed from each end).

    ``scipy.stats.trim_mean(scores, 0.25)`` over all runs (and tasks): of n scores,
    ``floor(n / 4)`` are cut from each end, so with fewer than 4 runs it is the plain mean.

    Args:
        scores (array [R] or [R, T]): per-run scores.

    Returns:
        float: the IQM, in the scores' unit.
    """
    return float(_iqm(*_strata(scores, "scores")))


def iqm_interval(scores: Any, rng: np.random.Generator, confidence: float = CONFIDENCE,
                 n_resamples: int = N_RESAMPLES) -> Estimate:
    """The IQM of the scores with its stratified-bootstrap percentile interval.

    Args:
        scores (array [R] or [R, T]): per-run scores; runs are resampled within each task.
        rng (numpy.random.Generator): the draws (see :func:`bootstrap_rng`).
        confidence (float): confidence level, in (0, 1).
        n_resamples (int): bootstrap resamples.

    Returns:
        Estimate: the IQM and its interval; NaN bounds when a task has a single run.
    """
    strata = _strata(scores, "scores")
    value = float(_iqm(*strata))
    if min(len(s) for s in strata) < 2:
        return Estimate(value, float("nan"), float("nan"))
    low, high = _percentile_interval(tuple(strata), _iqm, rng, confidence, n_resamples)
    return Estimate(value, float(low), float(high))


def _improvement(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    """P(X > Y) (ties 1/2) averaged over tasks; ``samples`` are X's tasks, then Y's."""
    from scipy.stats import mannwhitneyu

    tasks = len(samples) // 2
    shares = []
    for x, y in zip(samples[:tasks], samples[tasks:], strict=True):
        # U of x counts the pairs (x_i, y_j) with x_i > y_j, plus 1/2 per tie. Only the
        # statistic is used: 'asymptotic' saves the exact p-value's cost.
        u = mannwhitneyu(x, y, axis=axis, method="asymptotic").statistic
        shares.append(u / (x.shape[axis] * y.shape[axis]))
    return np.mean(shares, axis=0)


def probability_of_improvement(x: Any, y: Any) -> float:
    """P(X > Y): the chance that a random run of arm X scores above a random run of arm Y.

    Per task, the Mann-Whitney U statistic of X over Y divided by ``n * m`` (the share of the
    ``n * m`` pairs of runs where X's is higher, a tie counting 1/2); averaged over tasks.

    Args:
        x (array [n] or [n, T]): arm X's per-run scores.
        y (array [m] or [m, T]): arm Y's, on the same T tasks.

    Returns:
        float: P(X > Y) in [0, 1]; ``P(X > Y) + P(Y > X) = 1``.
    """
    xs, ys = _strata(x, "x"), _strata(y, "y")
    if len(xs) != len(ys):
        raise ValueError(f"x and y must score the same tasks, got {len(xs)} and {len(ys)} tasks")
    return float(_improvement(*xs, *ys))


def improvement_interval(x: Any, y: Any, rng: np.random.Generator,
                         confidence: float = CONFIDENCE,
                         n_resamples: int = IMPROVEMENT_RESAMPLES) -> Estimate:
    """P(X > Y) with its stratified-bootstrap percentile interval.

    X's and Y's runs are resampled independently, within each task.

    Args:
        x (array [n] or [n, T]): arm X's per-run scores.
        y (array [m] or [m, T]): arm Y's, on the same T tasks.
        rng (numpy.random.Generator): the draws (see :func:`bootstrap_rng`).
        confidence (float): confidence level, in (0, 1).
        n_resamples (int): bootstrap resamples.

    Returns:
        Estimate: NaN bounds when an arm has a single run on a task.
    """
    xs, ys = _strata(x, "x"), _strata(y, "y")
    if len(xs) != len(ys):
        raise ValueError(f"x and y must score the same tasks, got {len(xs)} and {len(ys)} tasks")
    value = float(_improvement(*xs, *ys))
    if min(len(s) for s in xs + ys) < 2:
        return Estimate(value, float("nan"), float("nan"))
    low, high = _percentile_interval((*xs, *ys), _improvement, rng, confidence, n_resamples)
    return Estimate(value, float(low), float(high))


def score_thresholds(score_sets: list[Any], points: int = 101) -> np.ndarray:
    """An even grid of thresholds tau over the range of every arm's scores, for the profiles."""
    values = np.concatenate([np.ravel(np.asarray(s, dtype=np.float64)) for s in score_sets])
    low, high = float(values.min()), float(values.max())
    if high - low < 1e-12:
        low, high = low - 0.5, high + 0.5
    margin = 0.02 * (high - low)
    return np.linspace(low - margin, high + margin, points)


@dataclass(frozen=True)
class Band:
    """A statistic at each point of a grid, with its pointwise bootstrap interval ([K] each)."""

    value: np.ndarray
    low: np.ndarray
    high: np.ndarray


def _mean_over_runs(values: np.ndarray, axis: int = -1) -> np.ndarray:
    return values.mean(axis=axis)


def _trim_over_runs(values: np.ndarray, axis: int = -1) -> np.ndarray:
    return _iqm(values, axis=axis)


def _band(per_run: np.ndarray, statistic: Any, rng: np.random.Generator, confidence: float,
          n_resamples: int) -> Band:
    """``statistic`` over the runs (axis 0) of ``per_run`` [R, K], for each of the K points."""
    value = statistic(per_run, axis=0)
    if per_run.shape[0] < 2:
        nan = np.full(value.shape, np.nan)
        return Band(value, nan, nan.copy())
    # One resample of the runs serves every point (scipy draws the run indices once per
    # resample and applies them along axis 0 of every column).
    low, high = _percentile_interval((per_run,), statistic, rng, confidence, n_resamples)
    return Band(value, np.asarray(low, float), np.asarray(high, float))


def performance_profile(scores: Any, thresholds: Any, rng: np.random.Generator,
                        confidence: float = CONFIDENCE,
                        n_resamples: int = BAND_RESAMPLES) -> Band:
    """The share of runs scoring above each threshold tau, with a bootstrap band.

    Args:
        scores (array [R]): one arm's per-run scores.
        thresholds (array [K]): the taus (see :func:`score_thresholds`).
        rng (numpy.random.Generator): the draws (see :func:`bootstrap_rng`); one resample of
            the runs serves every point.
        confidence (float): confidence level of the pointwise band, in (0, 1).
        n_resamples (int): bootstrap resamples.

    Returns:
        Band: ``value[k]`` = share of runs with score > ``thresholds[k]``, in [0, 1].
    """
    (runs,) = _strata(np.ravel(np.asarray(scores, dtype=np.float64)), "scores")
    taus = np.asarray(thresholds, dtype=np.float64)
    above = (runs[:, None] > taus[None, :]).astype(np.float64)  # [R, K]
    return _band(above, _mean_over_runs, rng, confidence, n_resamples)


def sample_efficiency(rates: Any, rng: np.random.Generator, confidence: float = CONFIDENCE,
                      n_resamples: int = BAND_RESAMPLES) -> Band:
    """The IQM over runs of R/s at each point of game time, with a bootstrap band.

    Args:
        rates (array [R, M]): per run, its mean R/s in each of M game-time segments (see
            :func:`segment_rates`).
        rng (numpy.random.Generator): the draws (see :func:`bootstrap_rng`); one resample of
            the runs serves every point.
        confidence (float): confidence level of the pointwise band, in (0, 1).
        n_resamples (int): bootstrap resamples.

    Returns:
        Band: ``value[m]`` = IQM over runs of segment m's R/s.
    """
    array = np.asarray(rates, dtype=np.float64)
    if array.ndim != 2 or 0 in array.shape or not np.all(np.isfinite(array)):
        raise ValueError(f"rates must be a finite 2-D array [R, M], got shape {array.shape}")
    return _band(array, _trim_over_runs, rng, confidence, n_resamples)


def segment_minutes(minutes: float) -> float:
    """Game minutes per point of a sample-efficiency curve: 1, or a tenth of a run under 10."""
    return 1.0 if minutes >= 10 else minutes / 10.0


def segment_rates(rates: Any, bin_seconds: float, minutes_per_segment: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per run, the mean R/s over consecutive segments of game time (a trailing part dropped).

    Args:
        rates (array [R, nbins]): R/s per run and bin.
        bin_seconds (float): game seconds per bin.
        minutes_per_segment (float): game minutes per segment (rounded to whole bins, >= 1 bin).

    Returns:
        (segments [R, M] R/s, centres [M] game minutes), M = nbins // bins per segment.
    """
    array = np.asarray(rates, dtype=np.float64)
    per = max(1, round(minutes_per_segment * 60.0 / bin_seconds))
    count = array.shape[1] // per
    segments = array[:, : count * per].reshape(array.shape[0], count, per).mean(axis=2)
    centres = (np.arange(count) + 0.5) * per * bin_seconds / 60.0
    return segments, centres


__all__ = [
    "BAND_RESAMPLES",
    "BOOTSTRAP_SEED",
    "CONFIDENCE",
    "IMPROVEMENT_RESAMPLES",
    "NON_LEARNING_KINDS",
    "N_RESAMPLES",
    "Band",
    "Estimate",
    "bootstrap_rng",
    "improvement_interval",
    "interquartile_mean",
    "iqm_interval",
    "performance_profile",
    "probability_of_improvement",
    "sample_efficiency",
    "score_thresholds",
    "segment_minutes",
    "segment_rates",
]
