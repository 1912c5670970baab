"""Tuning sweep for the neoRL agent: R runs x M game minutes per setting, on one core.

Each setting is a JSON object of AgentConfig fields (plus optional runs, minutes, seed). Prints and
appends one JSON line per setting: mean R/s over game minutes 0-5, 5-10 and 10-15 (the 10-15 one
with the 95 % interval over runs), wall seconds and agent-steps per second.

    python benchmarks/tune_neorl.py '[{"modalities": ["pc", "ovc"], "alpha": 0.05}]' out.jsonl
"""

import json
import sys
import time

import numpy as np

from neorl_torch.agent.config import AgentConfig
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.metrics import mean_interval
from neorl_torch.train.trainer import NeoRLTrainer


def main() -> None:
    settings, out = json.loads(sys.argv[1]), sys.argv[2]
    for setting in settings:
        agent = dict(setting)
        runs, minutes = agent.pop("runs", 20), agent.pop("minutes", 15.0)
        seed = agent.pop("seed", 0)
        config = TrainConfig(
            name="tune", runs=runs, minutes=minutes, seed=seed, agent=AgentConfig(**agent),
            value_map_every_minutes=0, checkpoint_every_seconds=1e9,
        )
        start = time.time()
        result = NeoRLTrainer(config, None, progress=False, tensorboard=False).train()
        rate = result.rewards / 0.2
        bins = int(60 / 0.2)

        def window(a: int, b: int, rate: np.ndarray = rate, bins: int = bins) -> float:
            return float(rate[:, a * bins : b * bins].mean())

        last = mean_interval(rate[:, 10 * bins : 15 * bins].mean(axis=1))
        line = {
            **setting, "m0_5": round(window(0, 5), 3), "m5_10": round(window(5, 10), 3),
            "m10_15": round(last.mean, 3), "ci": round(last.half_width, 3),
            "wall": round(time.time() - start), "sps": round(result.agent_steps_per_second),
        }
        print(json.dumps(line), flush=True)
        with open(out, "a") as handle:
            handle.write(json.dumps(line) + "\n")


if __name__ == "__main__":
    main()
