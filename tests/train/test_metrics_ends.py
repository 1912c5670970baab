"""The metrics' ends: the tail bins when fraction x bins is not whole, the smoothing's mirror."""

import numpy as np
import pytest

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
