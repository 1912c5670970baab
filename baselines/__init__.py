"""Baselines for the neoRL comparison studies on WaterWorld (DESIGN.md section 8).

One CleanRL-style file per baseline, each read top to bottom (``Args`` dataclass, ``make_env``,
policy or network, loop) and each a runner of the arm interface in :mod:`neorl_torch.arms`:

- :mod:`baselines.dqn`: DQN (torchrl ``DQNLoss``), R independent Q-networks in one vectorised
  call, on the flat observation or on the NRES one-hot features (arm kind ``dqn``), or, on the
  water maze (``task: watermaze``), convolutional Q-networks on its 32 x 32 pixels;
- :mod:`baselines.linear_q`: linear Q-learning on the NRES one-hot features (``linear-q``);
- :mod:`baselines.scripted`: uniform random actions (``random``, also on the water maze) and a
  scripted chase-the-nearest-green controller (``chase``).

:mod:`baselines.common` holds the plumbing they share (bins, progress, TensorBoard, seeds, CLI).
Each module runs as a script, e.g. ``python -m baselines.dqn --runs 4 --minutes 2``.
"""
