"""Run with the code before sparse OVF storage (a504118) first on PYTHONPATH: 2 runs of a small
agent with velocity tiles, 0.2 game minutes, saved as version-2 agent files (dense weights)."""

import sys
from pathlib import Path

from neorl_torch.agent.config import AgentConfig
from neorl_torch.envs.config import WaterWorldConfig
from neorl_torch.train.agent_file import write_agent_file
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.neorl_saved import neorl_payloads, saved_config
from neorl_torch.train.trainer import NeoRLTrainer

print(__import__("neorl_torch").__file__)
agent = {"modalities": ["pc"], "resolutions": [2, 3], "velocity_tiles": 2, "step_size": "count"}
config = TrainConfig(name="old", runs=2, minutes=0.2, seed=5, agent=AgentConfig(**agent))
trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False)
trainer.train()
cfg = saved_config("old-dense", "waterworld", {"agent": agent}, WaterWorldConfig(), 5, 0.2,
                   trainer.agent)
out = Path(sys.argv[1])
for p in neorl_payloads(trainer.agent, cfg, [0, 1], trainer.step):
    write_agent_file(out / f"run_{p['run']:04d}.pt", p)
    print(p["run"], {k: tuple(v.shape) for k, v in p["state"].items()})
