"""Training runs: configs, the neoRL trainer, the recorder of every arm, metrics and logs.

Map: :mod:`~neorl_torch.train.config` is :class:`~neorl_torch.train.config.TrainConfig` (one
training setup, from YAML); :mod:`~neorl_torch.train.trainer` is
:class:`~neorl_torch.train.trainer.NeoRLTrainer` (R neoRL runs fed by a torchrl collector, or by
the bit-identical lean loop of :mod:`~neorl_torch.train.lean` and its kernels, with resumable
checkpoints); :mod:`~neorl_torch.train.clock` rounds game time to whole batches;
:mod:`~neorl_torch.train.chunks` holds what a study asks of an arm and what the arm hands back
(:class:`~neorl_torch.train.chunks.ChunkRequest`, :class:`~neorl_torch.train.chunks.ArmResult`);
:mod:`~neorl_torch.train.recorder` is the one recorder of every arm (bins, catches, progress, escape
latencies, TensorBoard scalars); :mod:`~neorl_torch.train.metrics` bins rewards and computes
proficiency and its intervals; :mod:`~neorl_torch.train.tb` writes TensorBoard logs and
:mod:`~neorl_torch.train.value_map` the agent's value over the arena.
Layer 3: it builds on envs, nres and agent.
"""
