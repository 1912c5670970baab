"""The metrics at non-default settings and at their edges, each against hand-computed values.

Written against the survivors of mutation testing (docs/reliability.md, "Mutation testing"):
every test here fails on at least one small planted bug the older tests let through.
"""

import math
import re

import numpy as np
import pytest
import torch
from scipy.signal import butter, sosfiltfilt
from scipy.stats import t

from neorl_torch.train import metrics as m


def refused(call, message):
    """``call()`` raises ValueError whose message starts with ``message``."""
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        call()


# ---------------------------------------------------------------------------------------------
# Inputs: torch tensors, names in messages
# ---------------------------------------------------------------------------------------------


def test_torch_tensors_that_require_grad_are_detached_and_read_as_float64():
    rewards = torch.tensor([[1.0, 2.0, 3.0, 4.0]], requires_grad=True)
    binned = m.bin_rewards(rewards, 2)
    assert binned.dtype == np.float64 and binned.tolist() == [[3.0, 7.0]]
    assert m.reward_rate(torch.tensor([1.0, -2.0], requires_grad=True), 0.5).tolist() == [2, -4]


@pytest.mark.parametrize("call, message", [
    (lambda: m.bin_rewards("x", 2), "rewards must be an array of real numbers, got rewards of "
                                    "type str"),
    (lambda: m.RewardBinner(2, 0), "steps_per_bin must be a positive integer, got "
                                   "steps_per_bin=0"),
    (lambda: m.RewardBinner(2, 5).update("x"), "rewards must be an array of real numbers"),
    (lambda: m.RewardBinner(2, 5).update(np.ones(3)),
     "rewards must be a 2-D array [R, t] (or [R, t, 1]), got rewards of shape (3,)"),
    (lambda: m.reward_rate("x"), "binned must be an array of real numbers, got binned of "
                                 "type str"),
    (lambda: m.bin_minutes(3, bin_seconds=-1.0), "bin_seconds must be a positive finite number"),
    (lambda: m.nyquist_fraction(0.0), "cutoff_per_minute must be a positive finite number"),
    (lambda: m.nyquist_fraction(1.0, bin_seconds=0.0), "bin_seconds must be a positive finite"),
    (lambda: m.nyquist_fraction(150.0, bin_seconds=0.2),  # the Nyquist rate itself
     "cutoff_per_minute must be below the Nyquist rate of 150 cycles"),
    (lambda: m.butterworth_smooth(np.ones(5), 0.1, cutoff_per_minute=1.0),
     "cutoff (fraction of Nyquist) and cutoff_per_minute (cycles per game-minute) are two ways"),
    (lambda: m.butterworth_smooth("x"), "curve must be an array of real numbers"),
    (lambda: m.butterworth_smooth(3.0), "curve must have at least one axis [..., nbins], got "
                                        "curve=3.0"),
    (lambda: m.mean_interval("x"), "values must be an array of real numbers"),
    (lambda: m.mean_interval([1.0, np.nan]), "values must contain only finite numbers"),
    (lambda: m.mean_interval([np.nan, np.inf, 1.0]),
     "values must contain only finite numbers, got 2 NaN or infinite value(s) in values of "
     "shape (3,)"),
    (lambda: m.window_rate(np.ones((2, 9)), 0.0, 0.01, bin_seconds=0.0),
     "bin_seconds must be a positive finite number"),
    (lambda: m.window_rate("x", 0.0, 0.01), "rate_per_run must be an array of real numbers"),
    (lambda: m.window_rate(np.ones(9), 0.0, 0.01),
     "rate_per_run must be a 2-D array [R, nbins] (or [R, nbins, 1])"),
    (lambda: m.window_rate(np.ones((2, 9)), 0.0, math.nan),
     "window must be two finite numbers of game minutes, got 0.0-nan"),
    (lambda: m.final_proficiency("x"), "rate_per_run must be an array of real numbers"),
    (lambda: m.final_proficiency([[1.0, np.nan]]), "rate_per_run must contain only finite"),
    (lambda: m.final_proficiency(np.ones((2, 9)), fraction=1.5),
     "fraction must be a number in (0, 1], got fraction=1.5"),
    (lambda: m.time_to_fraction(np.ones(9), 0.0), "bin_seconds must be a positive finite"),
    (lambda: m.time_to_fraction(np.ones(9), fraction=0.0), "fraction must be a number in (0, 1]"),
    (lambda: m.time_to_fraction(np.ones(9), final_fraction=0.0),
     "final_fraction must be a number in (0, 1]"),
    (lambda: m.time_to_fraction("x"), "curve must be an array of real numbers"),
    (lambda: m.time_to_fraction([1.0, np.inf]), "curve must contain only finite numbers"),
    (lambda: m.summarize([[1.0, np.nan]]), "binned_rewards_per_run must contain only finite"),
])
def test_a_refusal_names_the_parameter_as_the_caller_spells_it(call, message):
    refused(call, message)


@pytest.mark.parametrize("function", [m.final_proficiency, m.summarize])
@pytest.mark.parametrize("shape", [(0, 3), (2, 0)])
def test_no_runs_or_no_bins_are_refused(function, shape):
    name = "rate_per_run" if function is m.final_proficiency else "binned_rewards_per_run"
    refused(lambda: function(np.ones(shape)), f"{name} must be a 2-D array [R, nbins] with at "
                                              f"least one run and one bin, got {name} of shape")


def test_one_bin_is_enough():
    final = m.final_proficiency([[3.0], [5.0]])
    assert final.per_run.tolist() == [3.0, 5.0] and final.num_bins == 1
    assert m.time_to_fraction([2.0], 6.0, smoothing=None) == pytest.approx(0.05)
    summary = m.summarize([[0.6], [1.2]], 6.0, smoothing=None)  # rates 0.1 and 0.2 R/s
    assert summary.final_mean == pytest.approx(0.15) and summary.minutes == pytest.approx(0.1)


# ---------------------------------------------------------------------------------------------
# Bins
# ---------------------------------------------------------------------------------------------


def test_steps_per_bin_defaults_to_worlds_fifty_steps_per_second():
    assert m.steps_per_bin_for() == 10
    assert m.steps_per_bin_for(0.5) == 25  # dt = 0.02 s by default


def test_steps_per_bin_tolerance_is_relative_to_the_steps_at_least_one():
    # 1e-9 of the ratio: 1e-7 off 10000 steps is whole, 1.5e-9 off one step is not.
    assert m.steps_per_bin_for(10000.0000001, 1.0) == 10000
    refused(lambda: m.steps_per_bin_for(1.0000000015, 1.0), "bin_seconds must be a whole")


def test_a_binners_state_restores_its_bins_and_pending_steps():
    rng = np.random.default_rng(4)
    rewards = rng.normal(size=(2, 23))
    whole = m.RewardBinner(2, 3)
    whole.update(rewards)
    first = m.RewardBinner(2, 3)
    first.update(rewards[:, :8])  # 2 bins and 2 pending steps
    state = first.state_dict()
    assert state["bins"].shape == (2, 2) and state["pending"] == 2
    np.testing.assert_allclose(state["partial"], rewards[:, 6:8].sum(axis=1))
    resumed = m.RewardBinner(2, 3)
    resumed.load_state_dict(state)
    assert (resumed.num_bins, resumed.pending_steps, resumed.num_steps) == (2, 2, 8)
    np.testing.assert_array_equal(resumed.bins, first.bins)
    resumed.update(rewards[:, 8:])
    np.testing.assert_allclose(resumed.bins, whole.bins, rtol=1e-12)
    assert resumed.pending_steps == whole.pending_steps == 2


def test_a_binners_state_is_read_as_float64_from_plain_lists():
    binner = m.RewardBinner(2, 4)
    binner.load_state_dict({"bins": [[1], [2]], "partial": [3, 4], "pending": 1})
    assert binner.bins.dtype == np.float64 and binner.bins.tolist() == [[1.0], [2.0]]
    state = binner.state_dict()
    assert state["partial"].dtype == np.float64 and state["partial"].tolist() == [3.0, 4.0]
    empty = m.RewardBinner(2, 4)
    empty.load_state_dict({"bins": np.zeros((2, 0)), "partial": [0.0, 0.0], "pending": 0})
    assert empty.bins.shape == (2, 0) and empty.num_bins == 0


@pytest.mark.parametrize("bins", [np.zeros(2), np.zeros((3, 1)), np.zeros((2, 1, 1))])
def test_a_binners_state_of_another_shape_is_refused(bins):
    refused(lambda: m.RewardBinner(2, 4).load_state_dict(
        {"bins": bins, "partial": [0.0, 0.0], "pending": 0}),
        f"binner state must hold bins [R=2, nbins], got {bins.shape}")


# ---------------------------------------------------------------------------------------------
# Smoothing: the documented recipe, exactly
# ---------------------------------------------------------------------------------------------


def _recipe(curve, wn, order):
    """sosfiltfilt over the curve mirrored at each end by max(ceil(3 / wn), 3 (2 sections + 1))
    bins (no further padding of its own), cut back: the docstring of butterworth_smooth."""
    sos = butter(order, wn, output="sos")
    pad = max(math.ceil(3.0 / wn), 3 * (2 * len(sos) + 1))
    widths = [(0, 0)] * (curve.ndim - 1) + [(pad, pad)]
    padded = np.pad(curve, widths, mode="symmetric")
    return sosfiltfilt(sos, padded, axis=-1, padlen=0)[..., pad : pad + curve.shape[-1]]


@pytest.mark.parametrize("wn, order", [(1.0 / 150.0, 2), (0.5, 4), (0.5, 2)])
def test_smoothing_is_the_documented_recipe(wn, order):
    # (1/150, 2): the pad is 3 / wn = 450 bins; at wn 0.5 it is the floor 3 (2 sections + 1).
    curves = np.random.default_rng(5).standard_normal((2, 40))
    got = m.butterworth_smooth(curves, wn, order=order)
    assert got.shape == (2, 40)
    np.testing.assert_allclose(got, _recipe(curves, wn, order), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(m.butterworth_smooth(curves[0], wn, order=order), got[0],
                               rtol=1e-12, atol=1e-13)


def test_smoothing_per_minute_reads_the_bin_length_it_is_given():
    curve = np.random.default_rng(6).standard_normal(300)
    got = m.butterworth_smooth(curve, cutoff_per_minute=3.0, bin_seconds=1.0)
    np.testing.assert_allclose(got, _recipe(curve, 0.1, 2), rtol=1e-12)  # 3 / (30 / 1 s)


# ---------------------------------------------------------------------------------------------
# Windows and tails
# ---------------------------------------------------------------------------------------------


def test_window_rate_is_per_run_over_the_whole_bins_inside_the_window():
    rates = np.arange(20.0).reshape(2, 10)  # 1 s bins; run 1 is run 0 plus 10
    per_second = 1.0 / 60.0
    # bins 2.4 .. 6.6: the whole bins 3, 4, 5
    np.testing.assert_allclose(m.window_rate(rates, 2.4 * per_second, 6.6 * per_second, 1.0),
                               [4.0, 14.0])
    # edges within 1e-9 bins of a bin boundary are on it: bins 3 .. 5 again
    np.testing.assert_allclose(m.window_rate(rates, (3 + 4e-10) / 60, (6 - 4e-10) / 60, 1.0),
                               [4.0, 14.0])
    # the end may pass the runs' length by 1e-9 minutes
    np.testing.assert_allclose(m.window_rate(rates, 0.0, 10 / 60 + 1e-9, 1.0), [4.5, 14.5])
    # a window that holds no whole bin is refused, even when it spans one bin's length
    refused(lambda: m.window_rate(rates, 0.5 / 60, 1.5 / 60, 1.0), "window must satisfy")


def test_a_tail_within_1e9_bins_of_whole_is_whole():
    rates = np.arange(10.0)[None, :]
    assert m.final_proficiency(rates, fraction=0.20000000004).num_bins == 2  # 2.0000000004
    assert m.final_proficiency(rates, fraction=0.2000000005).num_bins == 3  # 2.000000005


# ---------------------------------------------------------------------------------------------
# Time to a fraction and the summary, at non-default settings
# ---------------------------------------------------------------------------------------------


def test_time_to_fraction_with_the_whole_curve_as_final():
    curve = np.array([0.0, 1.0, 2.0, 3.0, 4.0])  # final over all bins: 2.0
    assert m.time_to_fraction(curve, 6.0, 0.9, final_fraction=1.0, smoothing=None) == \
        pytest.approx(0.25)  # the first bin >= 1.8 is bin 2


# Three runs at 0.5, 1 and 1.5 times a ramp 0 .. 9 R/s, in 6 s (0.1 minute) bins.
RAMP = np.arange(10.0)
BINNED = np.stack([0.5 * RAMP, RAMP, 1.5 * RAMP]) * 6.0


def test_summarize_reads_every_setting_it_is_given():
    s = m.summarize(BINNED, 6.0, final_fraction=0.5, fraction=0.5, confidence=0.5,
                    smoothing=None)
    # final proficiency per run: the mean of bins 5 .. 9 = 7 times 0.5, 1, 1.5
    assert s.final_mean == pytest.approx(7.0)
    assert s.final_half_width == pytest.approx(t.ppf(0.75, 2) * 3.5 / math.sqrt(3))
    # half of 7 is first reached in bin 4 (the mean curve is the ramp): its centre 0.45 min
    assert s.minutes_to_fraction == pytest.approx(0.45)
    assert (s.num_runs, s.minutes, s.fraction, s.confidence) == (3, pytest.approx(1.0), 0.5, 0.5)


def test_summarize_smooths_the_mean_curve_with_its_cutoff_and_order():
    rng = np.random.default_rng(7)
    curve = np.minimum(np.arange(600) / 300, 1.0) + 0.5 * rng.standard_normal(600)
    binned = np.stack([curve, curve + 0.2]) * 1.0  # 1 s bins
    rates_mean = curve + 0.1
    answers = {}
    for smoothing, order in ((3.0, 4), (3.0, 2), (1.0, 4)):
        s = m.summarize(binned, 1.0, smoothing=smoothing, order=order)
        final = m.final_proficiency(binned).mean
        want = m.time_to_fraction(rates_mean, 1.0, 0.9, final=final, smoothing=smoothing,
                                  order=order)
        assert s.minutes_to_fraction == pytest.approx(want)
        answers[smoothing, order] = want
    assert len(set(answers.values())) == 3  # the three settings give three answers
