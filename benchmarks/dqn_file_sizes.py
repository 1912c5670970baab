"""Sizes of saved DQN agent files, with and without the replay (docs/agent-files.md).

Trains one run of each DQN input (vector and nres on WaterWorld, pixels on the water maze) for
``--minutes`` game minutes with the defaults, saves its agent without and with its replay, and
prints each file's size and the replay items it holds.

    python benchmarks/dqn_file_sizes.py --minutes 15
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from neorl_torch.baselines import dqn
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.envs.watermaze import WaterMazeConfig
from neorl_torch.train.agent_file import write_agent_file
from neorl_torch.train.chunks import ChunkRequest

INPUTS = (("vector", "waterworld", WaterWorldConfig), ("nres", "waterworld", WaterWorldConfig),
          ("pixels", "watermaze", WaterMazeConfig))


def main() -> None:
    """Print one line per input and replay choice."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=15.0, help="game minutes of the run")
    parser.add_argument("--seed", type=int, default=1, help="the arm's seed")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        for observation, task, world in INPUTS:
            for replay in (False, True):
                start = time.perf_counter()
                request = ChunkRequest(
                    arm=observation, kind="dqn", params={"observation": observation},
                    run_ids=[0], seed=args.seed, minutes=args.minutes, task=task,
                    world=world(), save_agents=True, save_replay=replay,
                )
                payload = dqn.run(request).agents[0]
                path = write_agent_file(Path(folder) / f"{observation}-{replay}.pt", payload)
                items = payload["state"].get("replay.action", torch.zeros(0)).shape[0]
                print(f"{observation:6s} replay {'yes' if replay else 'no ':3s}: "
                      f"{path.stat().st_size / 1e6:7.2f} MB, {items} replay items "
                      f"({time.perf_counter() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
