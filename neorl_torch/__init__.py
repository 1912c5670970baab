"""neorl-torch: neoRL navigation agents and comparison studies on WaterWorld.

The package is built in layers; a module imports only from its own layer's package and from the
layers below it (``tests/test_layers.py`` checks every import):

0. base: :mod:`neorl_torch.keys` (TensorDict keys), :mod:`neorl_torch.config` (strict typed
   configs, ``ConfigError``), :mod:`neorl_torch.threads` (thread-pool sizes),
   :mod:`neorl_torch.compiled` (the one switch between reference code and compiled twins) and
   :mod:`neorl_torch.kernel_flags` (the compiled kernels' fast-math flags);
   :mod:`neorl_torch.code_paths` (the math libraries' portable code paths, pinned on import);
1. :mod:`neorl_torch.envs` (WaterWorld and the water maze, Gymnasium and torchrl faces) and
   :mod:`neorl_torch.nres` (tile maps, modalities), independent of each other;
2. :mod:`neorl_torch.agent`: the OVF layer, its kernels and the neoRL agent;
3. :mod:`neorl_torch.train`: training runs (config, trainer, recorder, metrics, logs);
4. :mod:`neorl_torch.baselines`: DQN, linear Q, random and chase (the top-level ``baselines/``
   folder of the repository);
5. :mod:`neorl_torch.studies`: comparison studies (spec, runner, run files, report, arm
   registry, the neoRL arm), and beside it :mod:`neorl_torch.playback`: saved agents used
   (``load_agent``, ``neorl-torch eval`` and ``watch``, videos), and :mod:`neorl_torch.gymnav`:
   neoRL, linear Q and DQN on any Gymnasium Box state space (Mountain Car, Acrobot);
6. :mod:`neorl_torch.cli`: the ``neorl-torch`` command (and :mod:`neorl_torch.docs_configs`,
   which writes ``docs/configs.md`` from the typed configs).

Importing the package registers the Gymnasium environment ``neorl_torch/WaterWorld-v0`` (it
loads no env code and no torch until ``gymnasium.make`` asks for it).
"""

from neorl_torch.code_paths import pin_code_paths

# Before any math library loads (gymnasium loads numpy): their portable code paths, so that a
# run's bits do not depend on the CPU (neorl_torch.code_paths).
pin_code_paths()

from gymnasium.envs.registration import register, registry  # noqa: E402

__version__ = "0.1.0"

#: Default time budget of the registered env: 15 game minutes at 50 steps per second.
DEFAULT_EPISODE_STEPS = 15 * 60 * 50

# ---- WaterWorld (continuing; the time limit is the only end) ----
if "neorl_torch/WaterWorld-v0" not in registry:
    register(
        id="neorl_torch/WaterWorld-v0",
        entry_point="neorl_torch.envs.waterworld:make_waterworld",
        vector_entry_point="neorl_torch.envs.waterworld:WaterWorldVectorEnv",
        max_episode_steps=DEFAULT_EPISODE_STEPS,
    )
