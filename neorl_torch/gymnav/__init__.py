"""neoRL on any Gymnasium env with a Box observation and a discrete action space.

- :mod:`neorl_torch.gymnav.envs`: the named tasks (Mountain Car, Acrobot with its tip's
  coordinates), their dimension names and the regions the agent may desire;
- :mod:`neorl_torch.gymnav.learners`: neoRL, linear Q and DQN on the same tiles, each R runs as
  tensors;
- :mod:`neorl_torch.gymnav.loop`: the episode loop over R env copies;
- :mod:`neorl_torch.gymnav.study`: the command that runs the comparison and the desire switch
  (``python -m neorl_torch.gymnav --help``; docs/gymnasium.md).
"""
