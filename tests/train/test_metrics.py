"""Tests for neorl_torch.train.metrics: bins, R/s, Butterworth smoothing, intervals, summaries."""

import math
import re

import numpy as np
import pytest
from scipy.stats import t

from neorl_torch.train import metrics
from neorl_torch.train.metrics import (
    RewardBinner,
    bin_minutes,
    bin_rewards,
    butterworth_smooth,
    final_proficiency,
    mean_interval,
    nyquist_fraction,
    reward_rate,
    steps_per_bin_for,
    summarize,
    time_to_fraction,
    window_rate,
)

# ---------------------------------------------------------------------------------------------
# Bins and rates
# ---------------------------------------------------------------------------------------------


def test_bin_rewards_sums_consecutive_steps_and_drops_incomplete_tail():
    rewards = np.array(
        [
            [1, 0, 0, -1, 1, 1, 1],
            [0, 0, 1, 0, 0, -1, 5],
        ],
        dtype=float,
    )
    binned = bin_rewards(rewards, steps_per_bin=3)
    # Bins are steps [0, 3) and [3, 6); step 6 is an incomplete bin and is dropped.
    np.testing.assert_array_equal(binned, [[1.0, 1.0], [1.0, -1.0]])
    assert binned.dtype == np.float64


def test_bin_rewards_accepts_torchrl_trailing_reward_dimension():
    rewards = np.arange(12, dtype=float).reshape(2, 6, 1)
    np.testing.assert_array_equal(bin_rewards(rewards, 2), bin_rewards(rewards[..., 0], 2))


def test_bin_rewards_with_fewer_steps_than_a_bin_gives_no_bins():
    assert bin_rewards(np.ones((3, 4)), steps_per_bin=10).shape == (3, 0)


def test_reward_rate_divides_by_bin_seconds():
    # 0.2 s bins (10 steps at 50 steps/s): one green creep in a bin is 5 R/s.
    np.testing.assert_allclose(reward_rate(np.array([[1.0, 0.0, -2.0]]), 0.2), [[5.0, 0.0, -10.0]])


def test_paper_bin_is_ten_steps_at_fifty_steps_per_second():
    assert steps_per_bin_for(0.2, 0.02) == 10


def test_bin_minutes_are_bin_centres_in_game_minutes():
    np.testing.assert_allclose(bin_minutes(3, 6.0), [0.05, 0.15, 0.25])


# ---------------------------------------------------------------------------------------------
# Streaming binner
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("chunk_sizes", [[10] * 10, [3, 7, 1, 0, 13, 29, 4, 33], [1] * 100, [100]])
def test_streaming_binner_matches_batch_binning_on_concatenation(chunk_sizes):
    rng = np.random.default_rng(0)
    rewards = rng.integers(-1, 2, size=(4, sum(chunk_sizes))).astype(float)
    binner = RewardBinner(num_runs=4, steps_per_bin=7)
    returned = []
    start = 0
    for size in chunk_sizes:
        returned.append(binner.update(rewards[:, start : start + size]))
        start += size
    expected = bin_rewards(rewards, 7)
    np.testing.assert_array_equal(binner.bins, expected)
    np.testing.assert_array_equal(np.concatenate(returned, axis=1), expected)
    assert binner.num_bins == expected.shape[1]
    assert binner.pending_steps == rewards.shape[1] % 7
    assert binner.num_steps == rewards.shape[1]


def test_streaming_binner_with_float_rewards_matches_batch_within_rounding():
    rng = np.random.default_rng(1)
    rewards = rng.normal(size=(3, 95))
    binner = RewardBinner(3, 10)
    for start in range(0, 95, 6):
        binner.update(rewards[:, start : start + 6])
    np.testing.assert_allclose(binner.bins, bin_rewards(rewards, 10), rtol=1e-12, atol=1e-12)


def test_streaming_binner_returns_only_the_bins_a_chunk_completes():
    binner = RewardBinner(num_runs=2, steps_per_bin=4)
    assert binner.update(np.ones((2, 3))).shape == (2, 0)
    np.testing.assert_array_equal(binner.update(np.ones((2, 6))), [[4.0, 4.0], [4.0, 4.0]])
    assert binner.pending_steps == 1


def test_streaming_binner_bins_are_read_only():
    binner = RewardBinner(1, 2)
    binner.update(np.ones((1, 4)))
    with pytest.raises(ValueError):
        binner.bins[0, 0] = 7.0


def test_streaming_binner_reset_forgets_bins_and_pending_steps():
    binner = RewardBinner(1, 3)
    binner.update(np.ones((1, 5)))
    binner.reset()
    assert binner.bins.shape == (1, 0)
    assert binner.num_steps == 0


# ---------------------------------------------------------------------------------------------
# Smoothing
# ---------------------------------------------------------------------------------------------


def test_smoothing_keeps_a_constant_curve_constant():
    np.testing.assert_allclose(butterworth_smooth(np.full(2000, 0.37)), 0.37, atol=1e-9)


def test_smoothing_softens_a_step_but_keeps_its_levels_far_from_it():
    curve = np.r_[np.zeros(1500), np.ones(1500)]  # a step at 5 game minutes (0.2 s bins)
    smooth = butterworth_smooth(curve, cutoff_per_minute=1.0, bin_seconds=0.2)
    # 2 minutes (600 bins) away from the step, both levels are kept.
    np.testing.assert_allclose(smooth[:900], 0.0, atol=1e-3)
    np.testing.assert_allclose(smooth[2100:], 1.0, atol=1e-3)
    # Zero phase: halfway at the step; smoothed, not jumping.
    assert smooth[1499] == pytest.approx(0.5, abs=0.01)
    assert 0.1 < smooth[1450] < 0.5 < smooth[1550] < 0.9


def test_smoothing_attenuates_a_high_frequency_sinusoid():
    bins = np.arange(3000)
    fast = np.sin(2 * np.pi * bins / 10)  # 30 cycles per game-minute at 0.2 s bins
    assert np.abs(butterworth_smooth(fast)).max() < 0.05
    slow = np.sin(2 * np.pi * bins / 3000)  # 0.1 cycles per game-minute: passes
    np.testing.assert_allclose(butterworth_smooth(slow)[300:-300], slow[300:-300], atol=0.02)


def test_smoothing_cutoff_as_fraction_of_nyquist_equals_cutoff_per_minute():
    rng = np.random.default_rng(2)
    curve = rng.normal(size=500)
    wn = nyquist_fraction(3.0, 0.2)
    assert wn == pytest.approx(0.02)
    np.testing.assert_allclose(
        butterworth_smooth(curve, wn), butterworth_smooth(curve, cutoff_per_minute=3.0)
    )


def test_smoothing_each_row_equals_smoothing_it_alone():
    rng = np.random.default_rng(3)
    curves = rng.normal(size=(3, 400))
    smooth = butterworth_smooth(curves)
    for row in range(3):
        np.testing.assert_allclose(smooth[row], butterworth_smooth(curves[row]))


@pytest.mark.parametrize("length", [1, 2, 3, 8, 50])
def test_smoothing_a_curve_shorter_than_the_filter_gives_about_its_mean(length):
    curve = np.arange(length, dtype=float)
    smooth = butterworth_smooth(curve)
    assert smooth.shape == (length,)
    np.testing.assert_allclose(smooth, curve.mean(), atol=0.01 * max(1, length))


def test_smoothing_an_empty_curve_gives_an_empty_curve():
    assert butterworth_smooth(np.zeros(0)).shape == (0,)


# ---------------------------------------------------------------------------------------------
# Intervals and final proficiency
# ---------------------------------------------------------------------------------------------


def test_mean_interval_matches_hand_computed_student_t():
    mean, half = mean_interval([1.0, 2.0, 3.0])
    assert mean == pytest.approx(2.0)
    # std (ddof=1) of [1, 2, 3] is 1, so the standard error is 1 / sqrt(3).
    assert half == pytest.approx(t.ppf(0.975, 2) / math.sqrt(3))


def test_mean_interval_over_runs_of_curves_is_per_bin():
    values = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    mean, half = mean_interval(values, confidence=0.9)
    np.testing.assert_allclose(mean, [2.0, 0.0])
    np.testing.assert_allclose(half, [t.ppf(0.95, 2) / math.sqrt(3), 0.0])


def test_mean_interval_of_one_run_has_nan_half_width():
    mean, half = mean_interval([0.4])
    assert mean == 0.4
    assert math.isnan(half)
    _, halves = mean_interval(np.ones((1, 5)))
    assert np.isnan(halves).all()


def test_final_proficiency_averages_the_last_tenth_of_each_run():
    rates = np.zeros((2, 20))
    rates[0, -2:] = [1.0, 3.0]  # the last 10 % of 20 bins is 2 bins
    rates[1, -2:] = 4.0
    rates[1, -3] = 100.0  # outside the last 10 %
    final = final_proficiency(rates)
    assert final.num_bins == 2
    np.testing.assert_allclose(final.per_run, [2.0, 4.0])
    assert final.mean == pytest.approx(3.0)
    assert final.half_width == pytest.approx(t.ppf(0.975, 1) * math.sqrt(2) / math.sqrt(2))


def test_window_rate_averages_the_bins_inside_the_window():
    # 1 bin = 0.2 s, so minutes 10-15 of a 30-minute run are bins 3000..4499.
    rates = np.zeros((2, 9000))
    rates[0, 3000:4500] = 2.0
    rates[1, 3000:3750] = 4.0  # half the window at 4 R/s
    rates[:, 2999] = rates[:, 4500] = 1000.0  # just outside
    np.testing.assert_allclose(window_rate(rates, 10, 15), [2.0, 2.0])
    np.testing.assert_allclose(window_rate(rates, 0, 30), rates.mean(axis=1))


def test_final_proficiency_takes_at_least_one_bin():
    assert final_proficiency(np.arange(5.0)[None, :], fraction=0.1).per_run.tolist() == [4.0]


# ---------------------------------------------------------------------------------------------
# Time to 90 %
# ---------------------------------------------------------------------------------------------


def _ramp_then_plateau(bin_seconds=0.2, ramp_minutes=10.0, total_minutes=20.0):
    minutes = bin_minutes(round(total_minutes * 60 / bin_seconds), bin_seconds)
    return np.minimum(minutes / ramp_minutes, 1.0)


def test_time_to_ninety_percent_on_a_linear_ramp():
    # 0 -> 1 R/s over 10 minutes, then 1 R/s: 90 % of the final 1 R/s is reached at 9 minutes.
    curve = _ramp_then_plateau()
    raw = time_to_fraction(curve, 0.2, smoothing=None)
    assert raw == pytest.approx(9.0, abs=0.2 / 60)  # within one bin
    assert time_to_fraction(curve, 0.2) == pytest.approx(9.0, abs=0.02)


def test_time_to_fraction_is_nan_when_final_proficiency_is_not_positive():
    assert math.isnan(time_to_fraction(np.zeros(100), 0.2))
    assert math.isnan(time_to_fraction(-_ramp_then_plateau(), 0.2))


def test_time_to_fraction_is_nan_when_the_curve_never_reaches_it():
    assert math.isnan(time_to_fraction(_ramp_then_plateau(), 0.2, final=2.0))


def test_summarize_reports_final_proficiency_interval_and_time():
    curve = _ramp_then_plateau()  # R/s
    runs = np.stack([curve * 0.8, curve, curve * 1.2]) * 0.2  # reward per 0.2 s bin
    summary = summarize(runs, 0.2)
    assert summary.num_runs == 3
    assert summary.minutes == pytest.approx(20.0)
    assert summary.final_mean == pytest.approx(1.0)
    assert summary.final_half_width == pytest.approx(t.ppf(0.975, 2) * 0.2 / math.sqrt(3))
    assert summary.minutes_to_fraction == pytest.approx(9.0, abs=0.02)


def test_summarize_of_one_run_has_nan_interval():
    summary = summarize(_ramp_then_plateau()[None, :] * 0.2, 0.2)
    assert summary.num_runs == 1
    assert math.isnan(summary.final_half_width)


# ---------------------------------------------------------------------------------------------
# Bad inputs
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: bin_rewards(np.ones((2, 10)), 0),
            "steps_per_bin must be a positive integer, got steps_per_bin=0",
        ),
        (
            lambda: bin_rewards(np.ones((2, 10)), 2.5),
            "steps_per_bin must be a positive integer, got steps_per_bin=2.5",
        ),
        (
            lambda: bin_rewards(np.ones(10), 2),
            "rewards must be a 2-D array [R, T] (or [R, T, 1]), got rewards of shape (10,)",
        ),
        (
            lambda: bin_rewards(np.array([[1.0, np.nan]]), 1),
            "rewards must contain only finite numbers, got 1 NaN or infinite value(s)",
        ),
        (
            lambda: RewardBinner(0, 10),
            "num_runs must be a positive integer, got num_runs=0",
        ),
        (
            lambda: RewardBinner(2, 10).update(np.ones((3, 5))),
            "rewards must have num_runs=2 rows [R, t], got rewards of shape (3, 5)",
        ),
        (
            lambda: reward_rate(np.ones(3), 0.0),
            "bin_seconds must be a positive finite number, got bin_seconds=0.0",
        ),
        (
            lambda: steps_per_bin_for(0.25, 0.02),
            "bin_seconds must be a whole positive number of steps of dt=0.02 game seconds, "
            "got bin_seconds=0.25",
        ),
        (
            lambda: butterworth_smooth(np.ones(10), 1.0),
            "cutoff must be a number in (0, 1), got cutoff=1.0",
        ),
        (
            lambda: butterworth_smooth(np.ones(10), 0.1, cutoff_per_minute=1.0),
            "give at most one, got cutoff=0.1 and cutoff_per_minute=1.0",
        ),
        (
            lambda: butterworth_smooth(np.ones(10), cutoff_per_minute=200.0),
            "cutoff_per_minute must be below the Nyquist rate of 150 cycles per game-minute for "
            "bin_seconds=0.2, got cutoff_per_minute=200.0",
        ),
        (
            lambda: butterworth_smooth(np.ones(10), order=0),
            "order must be a positive integer, got order=0",
        ),
        (
            lambda: butterworth_smooth(np.array([1.0, np.inf])),
            "curve must contain only finite numbers",
        ),
        (
            lambda: mean_interval([1.0, 2.0], confidence=95),
            "confidence must be a number in (0, 1), got confidence=95",
        ),
        (
            lambda: mean_interval(np.zeros((0, 3))),
            "values must have at least one run along axis 0 [R, ...], got values of shape (0, 3)",
        ),
        (
            lambda: final_proficiency(np.ones((2, 10)), fraction=0.0),
            "fraction must be a number in (0, 1], got fraction=0.0",
        ),
        (
            lambda: final_proficiency(np.ones(10)),
            "rate_per_run must be a 2-D array [R, nbins] with at least one run and one bin, "
            "got rate_per_run of shape (10,)",
        ),
        (
            lambda: time_to_fraction(np.ones((2, 10)), 0.2),
            "curve must be a 1-D array [nbins] with at least one bin (the mean over runs), "
            "got curve of shape (2, 10)",
        ),
        (
            lambda: time_to_fraction(np.ones(10), 0.2, final=math.nan),
            "final must be a finite number (R/s) or None, got final=nan",
        ),
        (
            lambda: summarize(np.ones(10), 0.2),
            "binned_rewards_per_run must be a 2-D array [R, nbins] with at least one run and "
            "one bin, got binned_rewards_per_run of shape (10,)",
        ),
        (
            lambda: window_rate(np.ones((2, 300)), 0.5, 2.0),
            "window must satisfy 0 <= start < end <= 1 game minutes (the runs' length) and hold "
            "at least one 0.2 s bin, got 0.5-2",
        ),
        (
            lambda: window_rate(np.ones((2, 300)), 0.5, 0.5),
            "window must satisfy 0 <= start < end",
        ),
        (
            lambda: bin_minutes(-1),
            "nbins must be a non-negative integer, got nbins=-1",
        ),
    ],
)
def test_bad_input_raises_naming_parameter_value_and_allowed(call, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        call()


def test_metrics_module_exports_its_public_api():
    for name in metrics.__all__:
        assert hasattr(metrics, name)
