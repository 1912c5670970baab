"""Baselines for the neoRL comparison studies on WaterWorld (docs/design.md, "Baselines").

This is the repository's top-level ``baselines/`` folder, installed as ``neorl_torch.baselines``
(layer 4: it builds on envs, nres, agent and train, and knows nothing of studies). Each baseline
has a CleanRL-style reference read top to bottom (``Args`` dataclass, ``make_env``, policy or
network, loop), its compiled twin beside it where a measurement asked for one, and is a runner
of the arm interface (:mod:`neorl_torch.train.chunks`):

- :mod:`~neorl_torch.baselines.dqn`: DQN (torchrl ``DQNLoss``), R independent Q-networks in one
  vectorised call, on the flat observation or on the NRES one-hot features (arm kind ``dqn``),
  or, on the water maze (``task: watermaze``), convolutional Q-networks on its 32 x 32 pixels;
  the reference is :mod:`~neorl_torch.baselines.dqn_reference`, its compiled twin
  :mod:`~neorl_torch.baselines.dqn_lean`;
- :mod:`~neorl_torch.baselines.ppo`: PPO with GAE (torchrl ``ClipPPOLoss``), R independent
  policy and value networks on the same inputs as DQN (``ppo``; docs/ppo.md);
- :mod:`~neorl_torch.baselines.linear_q`: linear Q-learning on the NRES one-hot features
  (``linear-q``);
- :mod:`~neorl_torch.baselines.scripted`: uniform random actions (``random``, also on the water
  maze) and a scripted chase-the-nearest-green controller (``chase``).

:mod:`~neorl_torch.baselines.common` holds the plumbing they share (the common arguments, typed
parameters and their checks, seeds, the CLI). Each arm's module runs as a script, e.g.
``python -m neorl_torch.baselines.dqn --runs 4 --minutes 2``.
"""
