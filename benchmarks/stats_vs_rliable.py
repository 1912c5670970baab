"""neorl_torch.studies.stats beside rliable on the same scores (docs/statistics.md).

rliable is not a dependency (docs/statistics.md says why); this check needs it in a scratch
environment, with pandas below 3 (arch 7.2, which rliable 1.2.0 caps itself to, fails to import
under pandas 3):

    pip install rliable 'pandas<3'
    python benchmarks/stats_vs_rliable.py

Point estimates must agree exactly; the intervals within bootstrap noise (rliable draws from
numpy's global state, so its intervals change from run to run).
"""

import numpy as np
from rliable import library as rly
from rliable import metrics

from neorl_torch.studies import stats


def main() -> None:
    gen = np.random.default_rng(7)
    a, b = gen.normal(1.0, 0.3, size=(20, 1)), gen.normal(0.8, 0.3, size=(20, 1))
    c, d = gen.gamma(2.0, 0.3, size=(12, 3)), gen.gamma(1.6, 0.3, size=(12, 3))
    for name, scores in (("IQM, 20 runs x 1 task", a), ("IQM, 12 runs x 3 tasks", c)):
        points, intervals = rly.get_interval_estimates(
            {"x": scores}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=10_000)
        ours = stats.iqm_interval(scores, stats.bootstrap_rng(0, name), n_resamples=10_000)
        low, high = intervals["x"][:, 0]
        print(f"{name}: rliable {points['x'][0]:.4f} [{low:.4f}, {high:.4f}]   "
              f"ours {ours.value:.4f} [{ours.low:.4f}, {ours.high:.4f}]")
    for name, (x, y) in (("P(X > Y), 20 runs x 1 task", (a, b)),
                         ("P(X > Y), 12 runs x 3 tasks", (c, d))):
        points, intervals = rly.get_interval_estimates(
            {"p": (x, y)}, metrics.probability_of_improvement, reps=2_000)
        ours = stats.improvement_interval(x, y, stats.bootstrap_rng(0, name))
        low, high = np.ravel(intervals["p"])
        print(f"{name}: rliable {float(np.ravel(points['p'])[0]):.4f} [{low:.4f}, {high:.4f}]   "
              f"ours {ours.value:.4f} [{ours.low:.4f}, {ours.high:.4f}]")
    taus = np.linspace(0.0, 2.0, 5)
    profile, band = rly.create_performance_profile({"x": a}, taus, reps=2_000)
    ours = stats.performance_profile(a[:, 0], taus, stats.bootstrap_rng(0, "profile"))
    print(f"profile at tau {taus.tolist()}:")
    print(f"  rliable {np.round(profile['x'], 3).tolist()} low {np.round(band['x'][0], 3).tolist()}"
          f" high {np.round(band['x'][1], 3).tolist()}")
    print(f"  ours    {np.round(ours.value, 3).tolist()} low {np.round(ours.low, 3).tolist()}"
          f" high {np.round(ours.high, 3).tolist()}")


if __name__ == "__main__":
    main()
