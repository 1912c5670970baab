"""Catch rates of uniform-random actions in WaterWorld (docs/design.md's reference figures).

    python benchmarks/catch_rates.py [--worlds 100] [--minutes 5] [--seed 0]
"""

import argparse

import numpy as np

from neorl_torch.envs import KIND_GREEN, KIND_RED, WaterWorldConfig, WaterWorldEngine


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=100)
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = WaterWorldConfig()
    engine = WaterWorldEngine(config, args.worlds, seed=args.seed)
    engine.reset()
    rng = np.random.default_rng(args.seed)
    steps = round(args.minutes * 60 * config.steps_per_second)
    green = np.zeros(args.worlds)
    red = np.zeros(args.worlds)
    for _ in range(steps):
        events = engine.step(rng.integers(0, 4, args.worlds))
        green += (events.caught & (events.contact_kind == KIND_GREEN)).sum(axis=1)
        red += (events.caught & (events.contact_kind == KIND_RED)).sum(axis=1)
    seconds = steps / config.steps_per_second
    for name, counts in (("green", green), ("red", red)):
        rate = counts / seconds
        print(f"{name}/s: {rate.mean():.4f} +- {rate.std(ddof=1) / np.sqrt(args.worlds):.4f} "
              f"(standard error over {args.worlds} worlds, {args.minutes:g} game min each)")


if __name__ == "__main__":
    main()
