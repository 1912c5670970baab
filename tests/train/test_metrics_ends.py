"""The metrics' ends: the tail bins when fraction x bins is not whole, the smoothing's mirror."""

import re

import numpy as np
import pytest

from neorl_torch.train import metrics as m
from neorl_torch.train.metrics import butterworth_smooth, final_proficiency


def test_final_proficiency_rounds_a_fractional_tail_up():
    rates = np.array([[0.0, 0.0, 0.0, 0.0, 3.0, 6.0, 9.0], [1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 4.0]])
    result = final_proficiency(rates, fraction=0.3)  # 0.3 x 7 = 2.1 bins: the last 3
    assert result.num_bins == 3
    np.testing.assert_allclose(result.per_run, [6.0, 7.0 / 3.0])
    assert final_proficiency(rates, fraction=0.2).num_bins == 2  # 1.4 -> 2
    assert final_proficiency(rates, fraction=0.01).num_bins == 1  # at least one
    assert final_proficiency(rates[:, :5], fraction=0.4).num_bins == 2  # whole: 2, not 3


@pytest.mark.parametrize("end", ["last", "first"])
def test_smoothing_extends_each_end_by_its_mirror_image(end):
    # The curve is extended by its mirror image, the end bin repeated (np.pad "symmetric"): its
    # smoothing is that of the curve followed by its mirror image, cut back. A spike in the end
    # bin shows the mode: a mirror without the end bin ("reflect") halves the result there, a
    # held end ("edge") multiplies it by 30.
    n = 2000
    curve = np.zeros(n)
    curve[-1 if end == "last" else 0] = 1.0
    smoothed = butterworth_smooth(curve)
    if end == "last":
        mirrored = butterworth_smooth(np.concatenate([curve, curve[::-1]]))[:n]
    else:
        mirrored = butterworth_smooth(np.concatenate([curve[::-1], curve]))[n:]
    np.testing.assert_allclose(smoothed, mirrored, atol=1e-7)


R2 = np.ones((2, 10))


@pytest.mark.parametrize("call, named", [
    (lambda: m.steps_per_bin_for(0.0), "bin_seconds=0.0"),
    (lambda: m.steps_per_bin_for(0.2, dt=-1.0), "dt=-1.0"),
    (lambda: m.steps_per_bin_for(0.02, dt=0.02), None),  # one step per bin is whole: allowed
    (lambda: m.steps_per_bin_for(0.05, dt=0.02), "bin_seconds=0.05 (2.5 steps)"),
    (lambda: m.RewardBinner(2, 0), "steps_per_bin"),
    (lambda: m.RewardBinner(2, 5).update(np.ones((3, 4))), "rewards"),
    (lambda: m.reward_rate("x"), "binned"),
    (lambda: m.reward_rate(R2, bin_seconds=0.0), "bin_seconds"),
    (lambda: m.bin_minutes(-1), "nbins"),
    (lambda: m.bin_minutes(0), None),  # no bins: an empty axis
    (lambda: m.bin_minutes(True), "nbins"),
    (lambda: m.bin_minutes(3, bin_seconds=-1.0), "bin_seconds"),
    (lambda: m.nyquist_fraction(0.0), "cutoff_per_minute"),
    (lambda: m.nyquist_fraction(1.0, bin_seconds=0.0), "bin_seconds"),
    (lambda: m.butterworth_smooth("x"), "curve"),
    (lambda: m.butterworth_smooth(np.ones(5), cutoff=2.0), "cutoff"),
    (lambda: m.mean_interval("x"), "values"),
    (lambda: m.mean_interval([1.0, np.nan]), "values"),
    (lambda: m.mean_interval([1.0, 2.0], confidence=1.0), "confidence"),
    (lambda: m.window_rate(R2, 0.0, 0.01, bin_seconds=0.0), "bin_seconds"),
    (lambda: m.final_proficiency(R2, fraction=0.0), "fraction"),
    (lambda: m.final_proficiency(R2, confidence=1.0), "confidence"),
])
def test_bad_arguments_are_refused_naming_the_parameter(call, named):
    # the message names the parameter as the caller spelled it (lower case), with its value
    if named is None:
        call()
        return
    with pytest.raises(ValueError, match=re.escape(named)):
        call()


def test_time_to_fraction_is_the_centre_of_the_first_bin_at_the_threshold():
    # 6 s bins (0.1 min); final = the last bin's 1.0 (10 % of 10 bins); raw curve (no smoothing)
    curve = np.array([0.0, 0.5, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    t = m.time_to_fraction
    assert t(curve, 6.0, 0.9, smoothing=None) == pytest.approx(0.25)  # bin 2 equals 0.9: met
    assert t(curve, 6.0, 1.0, smoothing=None) == pytest.approx(0.35)  # fraction 1 is allowed
    assert t(curve, 6.0, 0.5, smoothing=None, final=2.0) == pytest.approx(0.35)
    assert np.isnan(t(curve, 6.0, 0.9, smoothing=None, final=5.0))  # never reached


def test_time_to_fraction_smooths_with_the_bins_and_order_it_is_given():
    rng = np.random.default_rng(3)
    curve = np.minimum(np.arange(300) / 150, 1.0) + 0.3 * rng.standard_normal(300)
    for bin_seconds, order in ((0.2, 2), (1.0, 4)):
        smoothed = butterworth_smooth(curve, cutoff_per_minute=2.0, bin_seconds=bin_seconds,
                                      order=order)
        final = curve[-30:].mean()
        first = np.flatnonzero(smoothed >= 0.9 * final)[0]
        got = m.time_to_fraction(curve, bin_seconds, 0.9, smoothing=2.0, order=order)
        assert got == pytest.approx((first + 0.5) * bin_seconds / 60)
