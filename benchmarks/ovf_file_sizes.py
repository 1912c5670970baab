"""Saved-agent file sizes of the recommended agent: 4 runs of MINUTES game minutes, seed 0.

    python benchmarks/ovf_file_sizes.py MINUTES OUT_FOLDER
    PYTHONPATH=OLD_TREE python benchmarks/ovf_file_sizes.py MINUTES OUT_FOLDER  # another tree
"""

import os
import sys
from pathlib import Path

from neorl_torch.agent.config import AgentConfig
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.train.agent_file import write_agent_file
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.neorl_saved import neorl_payloads, saved_config
from neorl_torch.train.trainer import NeoRLTrainer

REC = {"modalities": ["pc", "ovc"], "resolutions": [5, 7, 11, 13], "aversion_balance": True,
       "step_size": "count", "gamma": 0.95, "exploration_bonus": 0.1, "velocity_tiles": 5}


def main() -> None:
    minutes, out = float(sys.argv[1]), Path(sys.argv[2])
    config = TrainConfig(name="f", runs=4, minutes=minutes, seed=0, agent=AgentConfig(**REC),
                         value_map_every_minutes=0, checkpoint_every_seconds=1e9)
    trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False)
    trainer.train(resume=False)
    cfg = saved_config("rec", "waterworld", {"agent": REC}, WaterWorldConfig(), 0, minutes,
                       trainer.agent)
    sizes = []
    for p in neorl_payloads(trainer.agent, cfg, [0, 1, 2, 3], trainer.step):
        f = write_agent_file(out / f"run_{p['run']:04d}.pt", p)
        sizes.append(os.path.getsize(f) / 1e6)
    print(__import__("neorl_torch").__file__, minutes, "MB per file",
          [round(s, 2) for s in sizes])


if __name__ == "__main__":
    main()
