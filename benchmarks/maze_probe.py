"""Where a neoRL agent goes in the water maze: reaches, speed and wall time per game minute.

Trains R runs of the maze's neoRL arm (the same parts as a study's ``kind: neorl`` arm on
``task: watermaze``) and prints, per game minute: platform reaches per second (mean and per run),
mean speed, the share of steps spent against a wall and in a corner, and the mean distance to the
platform. At the end, for each run's last state, the desire-weighted action values split by
resolution (which maps steer the agent, and how strongly each resolution is desired).

    python benchmarks/maze_probe.py '{"modality": "pc", "desire_after_minutes": 3}' \
        --runs 4 --minutes 6 --seed 100

The JSON is the arm's ``params`` (as in a study config). ``--seed`` is the arm seed itself (a
study derives its arms' seeds from the study seed and the arm name). The docs' water-maze tuning
table was made with this script on seed 100.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from tensordict import TensorDict

from neorl_torch import keys
from neorl_torch.envs.watermaze import REACHED, WaterMazeConfig
from neorl_torch.studies.neorl_arm import _maze_parts, validate_neorl
from neorl_torch.train.chunks import ChunkRequest
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.trainer import NeoRLTrainer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("params", help="the neoRL arm's params, JSON")
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--minutes", type=float, default=6.0)
    parser.add_argument("--seed", type=int, default=100)
    args = parser.parse_args()
    params, R, minutes, seed = json.loads(args.params), args.runs, args.minutes, args.seed
    world = WaterMazeConfig()
    request = ChunkRequest(arm="probe", kind="neorl", params=params, run_ids=list(range(R)),
                           seed=seed, minutes=minutes, world=world, task="watermaze")
    arm = validate_neorl(params, "probe", "watermaze")
    config = TrainConfig(name="probe", runs=R, minutes=minutes, seed=seed, env={},
                         agent=arm.agent, batch_seconds=arm.batch_seconds,
                         value_map_every_minutes=0.0)
    env, agents = _maze_parts(request, arm, seed)
    after = params.get("desire_after_minutes")
    steps_per_minute = 60 * world.steps_per_second
    record: dict[str, list[np.ndarray]] = {"pos": [], "vel": [], "reach": []}

    def on_phase(trainer: NeoRLTrainer, step: int) -> None:
        if after is not None:
            trainer.agent.set_desire([0.0, 0.0] if step < after * steps_per_minute else [1.0, 0.0])

    def on_batch(trainer: NeoRLTrainer, batch: TensorDict) -> None:
        nxt = batch.get("next")
        record["pos"].append(nxt.get(keys.AGENT_POSITION).numpy())
        record["vel"].append(nxt.get(keys.AGENT_VELOCITY).numpy())
        record["reach"].append(nxt.get(REACHED).numpy())

    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False, on_phase=on_phase,
                           env=env, agent=agents, on_batch=on_batch)
    start = time.time()
    trainer.train()
    print(f"wall {time.time() - start:.0f}s")
    pos, vel, reach = (np.concatenate(record[k], 1) for k in ("pos", "vel", "reach"))
    lo, hi = world.platform_radius + 0.01, world.world_size - world.platform_radius - 0.01
    platform = np.array(world.platform_position)
    for m in range(int(minutes)):
        part = slice(m * steps_per_minute, (m + 1) * steps_per_minute)
        p, v, r = pos[:, part], vel[:, part], reach[:, part]
        at_wall = (p <= lo) | (p >= hi)
        distance = np.linalg.norm(p - platform, axis=-1)
        print(f"min {m}: R/s {r.sum(1).mean() / 60:.3f} per run {np.round(r.sum(1) / 60, 2)} "
              f"speed {np.linalg.norm(v, axis=-1).mean():.0f} wall {at_wall.any(-1).mean():.2f} "
              f"corner {at_wall.all(-1).mean():.2f} distance {distance.mean():.0f}")
    agent = trainer.agent
    for m in agent.modalities:
        state = TensorDict({keys.AGENT_POSITION: torch.tensor(pos[:, -1]).float(),
                            keys.AGENT_VELOCITY: torch.tensor(vel[:, -1]).float(),
                            keys.BOARD_RESET: torch.zeros(R, dtype=torch.bool)}, batch_size=[R])
        if m.name != "pc":
            break  # a latent modality needs the pixels; the split is for PC
        q = agent.layers[m.name].values(m.features(state))[:, 0]  # [R, A, K]
        _, desire = agent.desire(m, state)
        block = m.navigation_map.resolution_of_feature()
        for r in range(R):
            split = torch.stack([(q[r][:, block == j] * desire[r, 0][block == j]).sum(-1)
                                 for j in range(m.navigation_map.num_resolutions)])
            top = [round(float(desire[r, 0][block == j].max()), 3)
                   for j in range(m.navigation_map.num_resolutions)]
            print(f"run {r} at {pos[r, -1].round(0)} velocity {vel[r, -1].round(0)}: action "
                  f"values N S E W by resolution\n{split.numpy().round(3)}\n"
                  f"  largest desire per resolution {top}")


if __name__ == "__main__":
    main()
