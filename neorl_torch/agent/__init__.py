"""The neoRL agent: orthogonal value functions over NRES modalities, for R independent runs at once.

Map: :mod:`~neorl_torch.agent.ovf` is the OVF layer (one block-sparse linear layer per modality,
with closed-form off-policy TD learning) and :mod:`~neorl_torch.agent._ovf_kernels` its fused
numba loops (a pure-torch path computes the same); :mod:`~neorl_torch.agent.policy` is
:class:`~neorl_torch.agent.policy.NeoRLAgent`, the tensordict module a torchrl collector drives
(desire-weighted behaviour, learning from every stream); :mod:`~neorl_torch.agent.random` gives
counter-based random numbers per run, so a run behaves the same whatever shares its batch;
:mod:`~neorl_torch.agent.config` is :class:`~neorl_torch.agent.config.AgentConfig` and
:func:`~neorl_torch.agent.config.build_agent`, the one place an agent is built from a config.
Layer 2: it builds on :mod:`neorl_torch.envs` (world sizes) and :mod:`neorl_torch.nres`.
"""
