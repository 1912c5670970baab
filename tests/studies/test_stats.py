"""The study statistics (IQM, probability of improvement, profiles, sample efficiency) against
values computed by hand."""

import numpy as np
import pytest

from neorl_torch.studies import stats


def _rng(*labels):
    return stats.bootstrap_rng(0, *labels)


def test_interquartile_mean_by_hand():
    # 8 runs: 2 trimmed from each end, the mean of the middle 4 (3, 4, 5, 6); outliers ignored.
    assert stats.interquartile_mean(np.arange(1.0, 9.0)) == pytest.approx(4.5)
    assert stats.interquartile_mean([10, 1, 2, 3, 100, 4, 5, 6]) == pytest.approx(4.5)
    # 5 runs: floor(5 / 4) = 1 from each end: mean(2, 3, 4).
    assert stats.interquartile_mean([1, 2, 3, 4, 50]) == pytest.approx(3.0)
    # Under 4 runs nothing is trimmed: the plain mean.
    assert stats.interquartile_mean([1.0, 2.0, 6.0]) == pytest.approx(3.0)
    # Runs x tasks are pooled: [1, 2, 3, 4, 10, 20, 30, 40] -> mean(3, 4, 10, 20).
    assert stats.interquartile_mean([[1, 10], [2, 20], [3, 30], [4, 40]]) == pytest.approx(9.25)


def test_probability_of_improvement_by_hand():
    # Pairs (x_i, y_j) with x_i > y_j: 1 -> one (0.5); 2 -> one, and two ties with 2 (1/2
    # each); 3 -> three. (1 + 2 + 3) / 9.
    x, y = [1.0, 2.0, 3.0], [2.0, 2.0, 0.5]
    assert stats.probability_of_improvement(x, y) == pytest.approx(6 / 9)
    assert stats.probability_of_improvement(y, x) == pytest.approx(3 / 9)
    assert stats.probability_of_improvement([5, 6], [1, 2, 3]) == 1.0
    assert stats.probability_of_improvement([1, 2], [1, 2]) == 0.5
    # Two tasks: the mean of the per-task probabilities (1 and 6/9).
    assert stats.probability_of_improvement([[5, 1], [6, 2], [7, 3]],
                                            [[1, 2], [2, 2], [3, 0.5]]) == pytest.approx(
        (1 + 6 / 9) / 2)


def test_probability_of_improvement_is_the_share_of_pairs():
    gen = np.random.default_rng(3)
    for _ in range(20):
        x, y = gen.integers(0, 4, size=gen.integers(1, 9)), gen.integers(0, 4, size=7)
        pairs = [1.0 if a > b else 0.5 if a == b else 0.0 for a in x for b in y]
        assert stats.probability_of_improvement(x, y) == pytest.approx(np.mean(pairs))


def test_intervals_hold_the_estimate_shrink_with_more_runs_and_repeat_under_a_seed():
    gen = np.random.default_rng(11)
    few, many = gen.normal(1.0, 0.3, 8), gen.normal(1.0, 0.3, 128)
    other_few, other_many = gen.normal(0.8, 0.3, 8), gen.normal(0.8, 0.3, 128)
    for small, large in ((stats.iqm_interval(few, _rng("a")), stats.iqm_interval(many, _rng("a"))),
                         (stats.improvement_interval(few, other_few, _rng("a", "b")),
                          stats.improvement_interval(many, other_many, _rng("a", "b")))):
        for estimate in (small, large):
            assert estimate.low <= estimate.value <= estimate.high
        assert large.high - large.low < 0.6 * (small.high - small.low)
    assert stats.iqm_interval(few, _rng("a")) == stats.iqm_interval(few, _rng("a"))
    assert stats.iqm_interval(few, _rng("a")) != stats.iqm_interval(few, _rng("b"))
    assert stats.improvement_interval(few, other_few, _rng("x")) == stats.improvement_interval(
        few, other_few, _rng("x"))


def test_the_bootstrap_is_stratified_by_task():
    # Task 0 scores 0, task 1 scores 100, 4 runs each. Resampling runs within each task keeps
    # 4 + 4 in every resample, so every resample's IQM (mean of the middle 4 of 8) is 50; a
    # bootstrap of the 8 runs pooled would draw 6 zeros now and then.
    scores = np.array([[0.0, 100.0]] * 4)
    estimate = stats.iqm_interval(scores, _rng("s"), n_resamples=2000)
    assert (estimate.value, estimate.low, estimate.high) == (50.0, 50.0, 50.0)
    # X beats Y on task 0 always and loses on task 1 always: P = 1/2 in every resample.
    x, y = np.array([[1.0, 0.0]] * 3), np.array([[0.0, 1.0]] * 3)
    estimate = stats.improvement_interval(x, y, _rng("s"))
    assert (estimate.value, estimate.low, estimate.high) == (0.5, 0.5, 0.5)


def test_one_run_has_no_interval_and_constant_scores_a_point_interval():
    estimate = stats.iqm_interval([2.0], _rng())
    assert estimate.value == 2.0 and np.isnan(estimate.low) and np.isnan(estimate.high)
    assert np.isnan(stats.improvement_interval([1.0], [0.0, 2.0], _rng()).low)
    assert stats.iqm_interval([3.0] * 5, _rng()) == stats.Estimate(3.0, 3.0, 3.0)


def test_performance_profile_by_hand():
    taus = np.array([0.0, 1.0, 2.5, 4.0])
    band = stats.performance_profile([1.0, 2.0, 3.0, 4.0], taus, _rng("p"))
    # Share of runs above tau (strictly): 4/4, 3/4 (1 is not above 1), 2/4, 0/4.
    assert band.value.tolist() == [1.0, 0.75, 0.5, 0.0]
    assert np.all(band.low <= band.value) and np.all(band.value <= band.high)
    assert (band.low[0], band.high[0], band.low[3], band.high[3]) == (1.0, 1.0, 0.0, 0.0)
    # 8 runs, half above 4.5: a resample with none (or all) above has chance 1/256, under the
    # 2.5 % tails, so the band at 4.5 lies strictly inside (0, 1).
    band = stats.performance_profile(np.arange(1.0, 9.0), [4.5], _rng("p"))
    assert 0.0 < band.low[0] < 0.5 < band.high[0] < 1.0


def test_score_thresholds_span_every_arm():
    taus = stats.score_thresholds([[1.0, 2.0], [0.0, 5.0]], points=11)
    assert taus[0] < 0.0 and taus[-1] > 5.0 and taus.shape == (11,)
    assert np.all(np.diff(taus) > 0)


def test_segment_rates_and_sample_efficiency_by_hand():
    rates = np.array([[1.0, 1.0, 3.0, 3.0, 9.0], [2.0, 4.0, 5.0, 5.0, 9.0]])
    # 2 bins of 0.3 s per segment (0.01 game minutes); the 5th bin is a partial segment, dropped.
    segments, centres = stats.segment_rates(rates, 0.3, 0.01)
    assert segments.tolist() == [[1.0, 3.0], [3.0, 5.0]]
    assert centres == pytest.approx([0.005, 0.015])
    # 4 runs: the IQM of each segment is the mean of its middle 2 runs.
    per_run = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0], [10.0, 1.0]])
    band = stats.sample_efficiency(per_run, _rng("c"))
    assert band.value.tolist() == [1.5, 1.0]
    assert band.low[1] == band.high[1] == 1.0  # every run scores 1 there
    assert band.low[0] <= 1.5 <= band.high[0] and band.high[0] > band.low[0]
    assert stats.segment_minutes(30) == 1.0 and stats.segment_minutes(2) == pytest.approx(0.2)


@pytest.mark.parametrize("bad", [[], [[]], [1.0, np.nan], [[[1.0]]]])
def test_bad_scores_are_refused_with_their_shape_or_values(bad):
    with pytest.raises(ValueError, match="scores"):
        stats.interquartile_mean(bad)


def test_probability_of_improvement_needs_the_same_tasks():
    with pytest.raises(ValueError, match="same tasks"):
        stats.probability_of_improvement(np.ones((3, 2)), np.ones((3, 3)))
