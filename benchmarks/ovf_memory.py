"""Bytes of OVF weights per run of the recommended agent with sparse storage, over game time.

Trains the agent of configs/paper-scale-recommended.yaml (PC+OVC, N5-N13, velocity tiles 5,
...) on WaterWorld and prints, at the given game minutes, the distribution over runs of what each
run holds: its stored rows (the zero row and the rows written, both modalities), its row tables
(8 bytes a feature) and the pool's room per run (the largest run's rows and the spare room of the
last growth, the same for every run of the batch); beside the dense layout's bytes.

    python benchmarks/ovf_memory.py [--runs 20] [--minutes 10,30,160] [--seed 0] [--blocks]

``--blocks`` adds, at each mark, the share of each feature block's features the runs stored
(the range over runs), per modality.
"""

from __future__ import annotations

import argparse
import time

import torch

from neorl_torch.agent.config import AgentConfig
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.trainer import NeoRLTrainer

RECOMMENDED = {"modalities": ["pc", "ovc"], "resolutions": [5, 7, 11, 13],
               "aversion_balance": True, "step_size": "count", "gamma": 0.95,
               "exploration_bonus": 0.1, "velocity_tiles": 5}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--minutes", default="10,30,160", help="game minutes to report at")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--blocks", action="store_true", help="stored share per feature block")
    args = parser.parse_args()
    marks = sorted(float(m) for m in args.minutes.split(","))
    config = TrainConfig(name="ovf-memory", runs=args.runs, minutes=marks[-1], seed=args.seed,
                         agent=AgentConfig(**RECOMMENDED), value_map_every_minutes=0,
                         checkpoint_every_seconds=1e9)
    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False)
    per_minute = 60 * trainer.world.steps_per_second
    dense_mb = sum(layer.num_parameters() * 4 for layer in trainer.agent.layers.values()) / 1e6
    print(f"recommended agent, {args.runs} runs, seed {args.seed}; dense layout "
          f"{dense_mb:.2f} MB of weights a run")
    print(f"{'game min':>8} {'stored MB/run: min':>19} {'median':>7} {'mean':>7} {'max':>7} "
          f"{'pool MB/run':>12} {'of dense':>9} {'wall s':>7}")
    start, pending = time.perf_counter(), list(marks)

    def report(step: int) -> None:
        agent = trainer.agent
        stored = agent.stored_bytes().double() / 1e6  # [R]: rows in use + row tables
        pool = agent.weight_bytes() / args.runs / 1e6
        tables = sum(8 * layer.num_features for layer in agent.layers.values()) / 1e6
        q = torch.quantile(stored, torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)).tolist()
        print(f"{step / per_minute:>8.1f} {q[0]:>19.2f} {q[1]:>7.2f} {stored.mean():>7.2f} "
              f"{q[2]:>7.2f} {pool + tables:>12.2f} {stored.mean() / dense_mb:>9.1%} "
              f"{time.perf_counter() - start:>7.0f}", flush=True)
        if args.blocks:
            for name, layer in agent.layers.items():
                stored_rows = (layer.rows != 0).double()  # [R, F]
                shares = [stored_rows[:, b.f0 : b.f0 + b.size].mean(dim=1) for b in layer.blocks]
                print(f"  {name}: stored share per block (min-max over runs): " + ", ".join(
                    f"{float(x.min()):.0%}-{float(x.max()):.0%}" for x in shares), flush=True)

    def on_phase(trainer: NeoRLTrainer, step: int) -> None:
        while pending and step >= pending[0] * per_minute:
            pending.pop(0)
            report(step)

    trainer.on_phase = on_phase
    trainer.train(resume=False)
    while pending:
        pending.pop(0)
        report(trainer.step)


if __name__ == "__main__":
    main()
