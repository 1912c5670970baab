"""Catch rates under uniform-random actions against docs/design.md's reference figures."""

from __future__ import annotations

import math

import numpy as np

from neorl_torch.envs import KIND_GREEN, KIND_RED, WaterWorldEngine

# Reference rates (catches per game second) for uniform-random actions on the default world. DESIGN:
# "with disc contact expect about 0.25 and 0.16"; PLE's box contact gives 0.30 and 0.21. Measured
# with this engine, B = 100 worlds x 30 game minutes (3000 world-minutes, engine seed 12345, actions
# from default_rng(12345)): 0.2514 +- 0.0012 green/s, 0.1668 +- 0.0009 red/s. An independent numpy
# transcription of docs/design.md's rules (no pymunk; 400 worlds x 5 minutes) gave 0.2499 and 0.1671
# with disc contact, 0.300 and 0.199 with box contact (|dx|, |dy| < 2r) and 0.129 and 0.085 with
# contact radius r instead of 2r.
GREEN_PER_S = 0.251
RED_PER_S = 0.167

NUM_WORLDS, MINUTES, SEED = 20, 5, 0


def test_random_actions_catch_greens_and_reds_at_the_design_rates():
    engine = WaterWorldEngine(num_worlds=NUM_WORLDS, seed=SEED)
    engine.reset()
    steps = MINUTES * 60 * engine.config.steps_per_second
    actions = np.random.default_rng(SEED).integers(0, 4, (steps, NUM_WORLDS))
    green = red = 0
    for a in actions:
        events = engine.step(a)
        green += int((events.caught & (events.contact_kind == KIND_GREEN)).sum())
        red += int((events.caught & (events.contact_kind == KIND_RED)).sum())
    seconds = NUM_WORLDS * MINUTES * 60.0  # 6000 world-seconds
    # Catches are close to a Poisson process (the per-world spread over 30 minutes in the long run
    # above matched sqrt(n)), so the standard error of a rate is sqrt(rate / seconds): 0.0065
    # green/s and 0.0053 red/s here. At 4 standard errors a correct engine fails with probability
    # ~1e-4, while box contact (0.300 green/s, 7.5 SE above) and contact radius r (0.129, 19 SE
    # below) fail for certain. Seed 0 measured 0.2553 green/s and 0.1675 red/s.
    for name, count, expected in (("green", green, GREEN_PER_S), ("red", red, RED_PER_S)):
        rate = count / seconds
        tolerance = 4 * math.sqrt(expected / seconds)
        assert abs(rate - expected) < tolerance, (name, rate, expected, tolerance)
    # The reference itself is DESIGN's "about 0.25 and 0.16".
    assert abs(GREEN_PER_S - 0.25) < 0.01 and abs(RED_PER_S - 0.16) < 0.01
