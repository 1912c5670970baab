"""The field's statistics for a set of arms, as a study's tables and figure show them.

Per arm, its runs' scores (each run's final R/s, or its mean R/s over a game-minute window) give
the IQM with its stratified-bootstrap interval; every pair of learning arms gives the probability
of improvement; every arm gives a performance profile and a sample-efficiency curve
(:mod:`neorl_torch.studies.stats`). ``summary.md``, ``windows.md`` and ``neorl-torch compare``
render them with :func:`iqm_cell` and :func:`improvement_markdown`; :func:`plot_arm_statistics`
draws ``statistics.png``.

The bootstrap draws of an arm come from its name (and of a pair, from the two names), so the
same arm gets the same interval in a study's summary and in ``neorl-torch compare``, whatever
other arms are beside it.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from neorl_torch.studies.stats import (
    BOOTSTRAP_SEED,
    NON_LEARNING_KINDS,
    Estimate,
    bootstrap_rng,
    improvement_interval,
    iqm_interval,
    performance_profile,
    sample_efficiency,
    score_thresholds,
    segment_minutes,
    segment_rates,
)
from neorl_torch.train.metrics import BIN_SECONDS, final_proficiency, reward_rate, window_rate


@dataclass
class ArmScores:
    """One arm's runs, as the statistics see them."""

    label: str
    """the arm in tables and figures (``<study>/<arm>`` where names clash across studies)"""
    name: str
    """the arm's own name: its bootstrap draws come from it"""
    kind: str
    """the arm's kind (random and chase do not learn: no probability of improvement)"""
    rates: np.ndarray
    """[R, nbins] R/s per run and 0.2 s bin"""
    scores: np.ndarray
    """[R] per-run score (R/s): final R/s, or mean R/s over the window"""

    @property
    def learns(self) -> bool:
        """Whether the arm is in the probability-of-improvement tables."""
        return self.kind not in NON_LEARNING_KINDS


def arm_scores(label: str, name: str, kind: str, rewards: np.ndarray,
               window: tuple[float, float] | None = None) -> ArmScores:
    """An arm's scores from its binned rewards [R, nbins] (rewards per 0.2 s bin).

    Without a window a run's score is its final R/s (mean over the last 10 % of its bins, the
    summary's final proficiency); with ``(start, end)`` its mean R/s over those game minutes.
    """
    rates = reward_rate(rewards, BIN_SECONDS)
    if window is None:
        scores = final_proficiency(rates).per_run
    else:
        scores = window_rate(rates, window[0], window[1], BIN_SECONDS)
    return ArmScores(label, name, kind, rates, np.asarray(scores, dtype=np.float64))


def arm_iqm(arm: ArmScores, seed: int = BOOTSTRAP_SEED) -> Estimate:
    """The IQM of the arm's scores with its 95 % stratified-bootstrap interval."""
    return iqm_interval(arm.scores, bootstrap_rng(seed, "iqm", arm.name))


def iqm_cell(estimate: Estimate) -> tuple[str, str]:
    """``("0.512", "[0.480, 0.540]")`` for a table; an empty interval where there is none."""
    interval = "" if math.isnan(estimate.low) else f"[{estimate.low:.3f}, {estimate.high:.3f}]"
    return f"{estimate.value:.3f}", interval


def improvement_matrix(arms: list[ArmScores], seed: int = BOOTSTRAP_SEED
                       ) -> dict[tuple[int, int], Estimate]:
    """P(arm i > arm j) with its interval, for every ordered pair of learning arms i != j.

    Each pair is bootstrapped once, in the order of its names (so the draws do not depend on
    the table's order); the reverse is its mirror, ``P(j > i) = 1 - P(i > j)`` with the interval
    ``[1 - high, 1 - low]`` (exact: the same resamples).
    """
    learning = [i for i, arm in enumerate(arms) if arm.learns]
    matrix = {}
    for a, i in enumerate(learning):
        for j in learning[a + 1:]:
            first, second = sorted((i, j), key=lambda k: (arms[k].name, arms[k].label))
            estimate = improvement_interval(
                arms[first].scores, arms[second].scores,
                bootstrap_rng(seed, "improvement", arms[first].name, arms[second].name))
            matrix[first, second] = estimate
            matrix[second, first] = Estimate(1.0 - estimate.value, 1.0 - estimate.high,
                                             1.0 - estimate.low)
    return matrix


def improvement_markdown(arms: list[ArmScores], matrix: dict[tuple[int, int], Estimate],
                         marked: set[tuple[int, int]] | None = None) -> list[str]:
    """The matrix as markdown lines: row X, column Y, cell P(X > Y) [95 % interval].

    ``marked`` pairs get a dagger (``neorl-torch compare --allow-different-worlds``: the two arms
    did not run on the same worlds). Empty when fewer than two arms learn.
    """
    learning = [i for i, arm in enumerate(arms) if arm.learns]
    if len(learning) < 2:
        return []
    lines = ["| P(row > column) |" + "".join(f" {arms[j].label} |" for j in learning),
             "|---|" + "---:|" * len(learning)]
    for i in learning:
        cells = []
        for j in learning:
            if i == j:
                cells.append("-")
                continue
            estimate = matrix[i, j]
            interval = ("" if math.isnan(estimate.low)
                        else f" [{estimate.low:.2f}, {estimate.high:.2f}]")
            dagger = " †" if marked and (i, j) in marked else ""
            cells.append(f"{estimate.value:.2f}{interval}{dagger}")
        lines.append(f"| {arms[i].label} |" + "".join(f" {c} |" for c in cells))
    return lines


def improvement_csv(arms: list[ArmScores], matrix: dict[tuple[int, int], Estimate]) -> str:
    """Every ordered pair of learning arms: x, y, P(x > y), its 95 % interval."""
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["x", "y", "probability_x_above_y", "low95", "high95"])
    for (i, j), estimate in sorted(matrix.items()):
        writer.writerow([arms[i].label, arms[j].label, estimate.value,
                         "" if math.isnan(estimate.low) else estimate.low,
                         "" if math.isnan(estimate.high) else estimate.high])
    return buffer.getvalue()


IMPROVEMENT_NOTE = (
    "P(row > column): the probability that a run of the row's arm scores above a run of the "
    "column's (the Mann-Whitney U statistic over n x m, a tie counting 1/2); in brackets its "
    "95 % stratified-bootstrap interval (each arm's runs resampled on their own). Learning arms "
    "only (not random, chase)."
)


def plot_arm_statistics(arms: list[ArmScores], path: Path, title: str | None = None,
                        score_name: str = "final R/s (last 10 %)") -> Path:
    """``statistics.png``: performance profiles (left) and sample-efficiency curves (right).

    Profile: the share of an arm's runs whose score is above tau, against tau, with a 95 %
    pointwise bootstrap band. Curve: the IQM over runs of R/s in each segment of game time (one
    game minute; a tenth of the run under 10 minutes), with a 95 % bootstrap band.
    """
    from neorl_torch.studies.plots import plot_profiles_and_curves

    taus = score_thresholds([arm.scores for arm in arms])
    longest = max(arm.rates.shape[1] for arm in arms) * BIN_SECONDS / 60.0
    per_segment = segment_minutes(longest)
    profiles, curves = {}, {}
    for arm in arms:
        profiles[arm.label] = (taus, performance_profile(
            arm.scores, taus, bootstrap_rng(BOOTSTRAP_SEED, "profile", arm.name)))
        segments, centres = segment_rates(arm.rates, BIN_SECONDS, per_segment)
        if segments.shape[1]:
            curves[arm.label] = (centres, sample_efficiency(
                segments, bootstrap_rng(BOOTSTRAP_SEED, "curve", arm.name)))
    counts = {arm.label: arm.scores.shape[0] for arm in arms}
    return plot_profiles_and_curves(profiles, curves, counts, path, title=title,
                                    score_name=score_name, segment_minutes=per_segment)
