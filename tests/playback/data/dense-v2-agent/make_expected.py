"""With the code before sparse storage: what the saved agents do on 25 steps of fresh worlds."""

import sys

import torch

from neorl_torch.playback import load_agent

folder = sys.argv[1]
agent = load_agent(folder)
env = agent.make_env(seed=11)
td = env.reset()
actions, values = [], []
for _ in range(25):
    td = agent(td)
    actions.append(td.get("action").clone())
    values.append(td.get("action_value").clone())
    td = env.step(td).get("next")
torch.save({"actions": torch.stack(actions), "action_values": torch.stack(values)},
           f"{folder}/expected.pt")
print(torch.stack(actions)[:5])
