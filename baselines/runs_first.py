"""R runs' networks computed runs-first, one batched matmul per layer: the same bits per run.

:class:`RunsFirst` evaluates the R stacked networks of a
:class:`~neorl_torch.baselines.dqn_networks.QNetwork` or ``PixelQNetwork`` so that run r's
outputs and gradients do not depend on which other runs share the chunk (the networks' own
vmapped call does not give that); :func:`clip_grad_norm_per_run` clips each run's gradient by
its own norm. PPO (:mod:`~neorl_torch.baselines.ppo`) learns with both.
"""

from __future__ import annotations

import torch

from neorl_torch.baselines.dqn_networks import PixelQNetwork, QNetwork


class RunsFirst(torch.nn.Module):
    """A network's R runs on [..., R, obs] inputs, computed in the layout [R, M, ...].

    One ``baddbmm`` per layer: the dense layers, the convolutions of a ``PixelQNetwork`` (on
    their unfolded 4 x 4 patches) and a ``QNetwork``'s nres first layer (a gather of its
    active rows, summed). The same function with the same parameters as the network's own
    call, but run r gets the same bits in any chunk: the vmapped ``MultiAgentMLP``'s backward,
    ``embedding_bag``'s backward and grouped convolutions round with the number of runs, and a
    batched matmul of one matrix takes another kernel than of several, so a chunk of one run
    is computed beside a copy of itself (whose gradients are dropped).
    """

    def __init__(self, net: QNetwork | PixelQNetwork) -> None:
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Outputs [..., R, K] of observations [..., R, D_obs] (or images [..., R, 1, H, H])."""
        net = self.net
        pixels = isinstance(net, PixelQNetwork)
        per_run = 3 if pixels else 1  # dims of one run's observation
        lead, R = obs.shape[:-per_run - 1], obs.shape[-per_run - 1]
        x = obs.reshape(-1, *obs.shape[-per_run - 1:]).transpose(0, 1)  # [R, M, ...]
        layers = [(net.mlp.params[k]["weight"], net.mlp.params[k]["bias"])
                  for k in sorted(net.mlp.params.keys(), key=int)]
        first = [] if pixels or net.first is None else [(net.first.weight, net.first.bias)]
        convs = [(net.conv1.weight, net.conv1.bias), (net.conv2.weight, net.conv2.bias)] \
            if pixels else []
        if R == 1:
            x = x.expand(2, *x.shape[1:])
            first, convs, layers = (
                [(torch.cat([w, w.detach()]), torch.cat([b, b.detach()])) for w, b in group]
                for group in (first, convs, layers))
        x = x.contiguous()
        n, M = x.shape[:2]
        if pixels:
            h = 1.0 - (x.float() / 255 if x.dtype == torch.uint8 else x)
            h = h.reshape(n * M, *x.shape[2:])  # [n M, 1, H, H]
            for w, b in convs:  # conv 4x4, stride 2, padding 1: side -> side / 2
                side = h.shape[-1] // 2
                patches = torch.nn.functional.unfold(h, 4, stride=2, padding=1)
                patches = patches.view(n, M, -1, side * side).transpose(2, 3)
                h = torch.baddbmm(b.unsqueeze(1), patches.reshape(n, M * side * side, -1),
                                  w.flatten(2).transpose(1, 2))  # [n, M side^2, C_out]
                h = torch.relu(h).view(n, M, side * side, -1).transpose(2, 3)
                h = h.reshape(n * M, -1, side, side)
            h = h.reshape(n, M, -1)
        elif not first:
            h = net.input.vector(x)
        else:
            (w, b), = first
            index, value = net.input.sparse(x)  # [n, M, k]
            D, H = w.shape[1:]
            rows = (index + D * torch.arange(n).view(n, 1, 1)).reshape(-1, index.shape[-1])
            # rows gathered, then summed (embedding_bag's backward rounds with the runs)
            h = (w.reshape(n * D, H)[rows] * value.reshape(*rows.shape, 1)).sum(-2)
            h = torch.relu(h.view(n, -1, H) + b.unsqueeze(1))
        for i, (w, b) in enumerate(layers):
            h = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2))
            if i < len(layers) - 1:
                h = torch.relu(h)
        return h[:R].transpose(0, 1).reshape(*lead, R, -1)


def clip_grad_norm_per_run(params: list[torch.Tensor], max_norm: float) -> torch.Tensor:
    """``clip_grad_norm_`` run by run; returns the norms [R] before clipping.

    Run r's gradients (slice r of every parameter's leading run dimension) are scaled by
    ``min(1, max_norm / (|g_r| + 1e-6))``, |g_r| the norm of run r's slices only.
    """
    norms = sum(p.grad.flatten(1).square().sum(1) for p in params).sqrt()  # [R]
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for p in params:
        p.grad.mul_(scale.view(-1, *[1] * (p.dim() - 1)))
    return norms
