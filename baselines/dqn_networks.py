"""The DQN baseline's networks: R independent Q-networks evaluated as one call.

:class:`QInput` turns WaterWorld's flat observation into the network input (``vector``, or the
sparse ``nres`` one-hots of :class:`~neorl_torch.baselines.nres_features.NRESFeatures`);
:class:`QNetwork` is the MLP on it (a :class:`RunsLinear` first layer on the sparse input);
:class:`PixelQNetwork` the convolutional network on the water maze's image (grouped convolutions,
:class:`RunsConv2d`). :func:`init_runs` draws each run's initial weights from its own generator.
"""

from __future__ import annotations

import torch
from torch import nn

from neorl_torch.baselines.common import run_generators
from neorl_torch.baselines.nres_features import NRESFeatures
from neorl_torch.envs.config import WaterMazeConfig, WaterWorldConfig

#: WaterWorld's and the water maze's actions (accelerate up, down, left, right).
NUM_ACTIONS = 4


class QInput(nn.Module):
    """The flat observation [..., 4 + 5C] -> the network input (vector or nres).

    Args:
        observation (str): ``"vector"`` (D = 4 + 5C) or ``"nres"`` (D = (1 + C) x 377, one OVC
            block per creep slot; :class:`~neorl_torch.baselines.nres_features.NRESFeatures`).
        world (WaterWorldConfig): the world (size, speeds, creeps).
        share_ovc (bool): nres: all creeps share one OVC block (D = 2 x 377, as linear Q's
            default); two creeps on one feature add their signs.

    Attributes:
        size (int): D, the input width.
    """

    def __init__(self, observation: str, world: WaterWorldConfig, share_ovc: bool = False
                 ) -> None:
        super().__init__()
        self.observation = observation
        C = world.num_creeps
        W, v_agent, v_creep = world.world_size, world.max_agent_speed, world.creep_max_speed
        scale = [1 / W, 1 / W, 1 / v_agent, 1 / v_agent]
        scale += [1 / W, 1 / W, 1 / v_creep, 1 / v_creep, 1.0] * C
        self.register_buffer("scale", torch.tensor(scale, dtype=torch.float32))
        self.nres = NRESFeatures(world, share_ovc=share_ovc)
        self.size = len(scale) if observation == "vector" else self.nres.num_features

    def vector(self, obs: torch.Tensor) -> torch.Tensor:
        """The normalised flat observation [..., 4 + 5C]."""
        return obs * self.scale

    def sparse(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The active NRES inputs: indices in [0, D) and values (+1 PC, +-1 OVC), [..., n] each.

        n = (1 + C) x 6: per stream (PC, then one OVC stream per creep slot) one feature per
        resolution of the multi-resolution map.
        """
        return self.nres.from_observation(obs)

    def dense(self, obs: torch.Tensor) -> torch.Tensor:
        """The network input as a dense tensor [..., D] (what the first layer sees)."""
        if self.observation == "vector":
            return self.vector(obs)
        index, value = self.sparse(obs)  # shared OVC block: a feature's values add up
        return obs.new_zeros(*obs.shape[:-1], self.size).scatter_add_(-1, index, value)


class RunsLinear(nn.Module):
    """R independent ``nn.Linear(D, H)`` layers fed sparse inputs (index, value) pairs.

    Equal to the dense layer on the one-hot input, at the cost of its n active inputs only:
    ``out[..., r, :] = bias[r] + sum_j value[..., r, j] * weight[r, index[..., r, j]]``.
    Run r's output reads only ``weight[r]`` and ``bias[r]``.

    Args:
        num_runs (int): R.
        in_features (int): D.
        out_features (int): H.
    """

    def __init__(self, num_runs: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(num_runs, in_features, out_features))  # [R, D, H]
        self.bias = nn.Parameter(torch.zeros(num_runs, out_features))  # [R, H]
        self.register_buffer("runs", torch.arange(num_runs).unsqueeze(-1))  # [R, 1]

    def forward(self, index: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
        """Map (index, value) [..., R, n] to [..., R, H]."""
        R, D, H = self.weight.shape
        flat = (index + self.runs * D).reshape(-1, index.shape[-1])  # rows of weight.view(R*D, H)
        out = nn.functional.embedding_bag(
            flat, self.weight.view(R * D, H), per_sample_weights=value.reshape(flat.shape),
            mode="sum",
        )
        return out.view(*index.shape[:-1], H) + self.bias


class QNetwork(nn.Module):
    """R independent MLP Q-networks, ``[..., R, 4 + 5C] -> [..., R, A]``.

    vector: a ``MultiAgentMLP`` (``share_params=False``) of ``depth`` hidden layers on the
    normalised observation. nres: the first hidden layer is a :class:`RunsLinear` on the 1508
    NRES inputs (24 of them active), the rest a ``MultiAgentMLP``; the same function as the dense
    MLP on the one-hot input, 30 times cheaper.

    Run r's initial weights are drawn from (seed, run_ids[r]) with nn.Linear's default scheme
    U(-1/sqrt(fan_in), 1/sqrt(fan_in)), so they do not depend on the other runs of the chunk.
    Other learners reuse it with another number of ``outputs`` (PPO's policy logits, its state
    value), their own init stream ``purpose`` and, on nres, ``share_ovc``
    (:class:`QInput`).

    With ``dueling`` (Wang et al. 2016, "Dueling network architectures for deep RL") the output
    layer has 1 + A units, a state value V and A advantages, combined as
    ``Q(s, a) = V(s) + A(s, a) - mean_b A(s, b)`` (:func:`dueling_q`). Here the two streams share
    the hidden layers and are linear heads on the last one (Wang et al. give each stream a
    hidden layer of its own): the same functions as the plain head, learned differently: V
    moves with every sample, whatever its action.

    With ``linear_skip`` a linear map of the input to the action values is added to the
    output, ``Q = MLP(x) + x W_skip + b_skip`` (``W_skip`` [R, D, A], zero at the start): the
    network contains linear Q's model on the same input, and the MLP learns what it misses.
    """

    def __init__(self, observation: str, hidden: int, depth: int, world: WaterWorldConfig,
                 run_ids: list[int], seed: int, *, outputs: int = NUM_ACTIONS,
                 purpose: str = "dqn-init", share_ovc: bool = False,
                 dueling: bool = False, linear_skip: bool = False) -> None:
        from torchrl.modules import MultiAgentMLP

        super().__init__()
        R = len(run_ids)
        self.dueling = dueling
        self.input = QInput(observation, world, share_ovc)
        self.first = None
        width = self.input.size
        if observation == "nres":
            self.first = RunsLinear(R, self.input.size, hidden)
            width, depth = hidden, depth - 1
        self.mlp = MultiAgentMLP(
            n_agent_inputs=width,
            n_agent_outputs=outputs + 1 if dueling else outputs,
            n_agents=R,
            centralized=False,
            share_params=False,
            depth=depth,
            num_cells=hidden,
            activation_class=nn.ReLU,
        )
        layers = [(layer["weight"], layer["bias"]) for layer in self.mlp.params.values()]
        if self.first is not None:  # weight [R, D, H]: fan_in is D
            layers.insert(0, (self.first.weight.transpose(1, 2), self.first.bias))
        init_runs(layers, run_generators(seed, run_ids, purpose))
        # the linear term, zero at the start (its parameters stay out of init_runs' draws)
        self.skip = RunsLinear(R, self.input.size, outputs) if linear_skip else None

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Action values [..., R, A] of observations [..., R, 4 + 5C]."""
        if self.first is None:
            x = self.input.vector(obs)
            out = self.mlp(x)
        else:
            x = self.input.sparse(obs)
            out = self.mlp(torch.relu(self.first(*x)))
        q = dueling_q(out) if self.dueling else out
        if self.skip is None:
            return q
        if self.first is None:  # dense input [..., R, D] through [R, D, A]
            return q + torch.einsum("...rd,rda->...ra", x, self.skip.weight) + self.skip.bias
        return q + self.skip(*x)


def dueling_q(out: torch.Tensor) -> torch.Tensor:
    """A dueling head's action values: ``[..., 1 + A]`` (V, then A advantages) -> ``[..., A]``.

    ``Q(s, a) = V(s) + A(s, a) - mean_b A(s, b)`` (Wang et al. 2016, eq. 9): subtracting the
    mean makes V and A identifiable (the advantages of a state sum to 0).
    """
    value, advantage = out[..., :1], out[..., 1:]
    return value + advantage - advantage.mean(-1, keepdim=True)


def init_runs(layers: list[tuple[torch.Tensor, torch.Tensor]], generators: list[torch.Generator]
              ) -> None:
    """nn.Linear's / nn.Conv2d's default init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), run by run.

    Args:
        layers: (weight [R, out, in, ...], bias [R, out]) per layer, in order.
        generators: one per run; run r's draws come from its own generator only.
    """
    with torch.no_grad():
        for weight, bias in layers:
            bound = weight[0, 0].numel() ** -0.5  # fan_in = in x kernel size
            for r, g in enumerate(generators):
                weight[r].uniform_(-bound, bound, generator=g)
                bias[r].uniform_(-bound, bound, generator=g)


class RunsConv2d(nn.Module):
    """R independent ``nn.Conv2d(C_in, C_out, k, stride, padding)`` as one grouped convolution.

    The input is ``[N, R * C_in, H, W]`` (run r's channels at ``r * C_in ...``); with
    ``groups=R`` run r's output channels read only run r's input channels and its own weights
    ``weight[r]`` [C_out, C_in, k, k] and ``bias[r]`` [C_out]. The parameters are stored
    ``[R, ...]`` (as every other layer here) and flattened to the grouped layout in the call.
    """

    def __init__(self, num_runs: int, in_channels: int, out_channels: int, kernel_size: int,
                 stride: int, padding: int) -> None:
        super().__init__()
        k = kernel_size
        self.weight = nn.Parameter(torch.zeros(num_runs, out_channels, in_channels, k, k))
        self.bias = nn.Parameter(torch.zeros(num_runs, out_channels))
        self.stride, self.padding = stride, padding

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Map [N, R * C_in, H, W] to [N, R * C_out, H', W']."""
        return nn.functional.conv2d(
            x, self.weight.flatten(0, 1), self.bias.flatten(), stride=self.stride,
            padding=self.padding, groups=self.weight.shape[0],
        )


class PixelQNetwork(nn.Module):
    """R independent convolutional Q-networks on the maze image, [..., R, 1, H, H] -> [..., R, A].

    Per run: ink = 1 - pixels (background 0, agent 1, cues in between), conv 4x4 stride 2
    (``conv_channels``) + ReLU, conv 4x4 stride 2 (2 x ``conv_channels``) + ReLU (32 -> 16 -> 8),
    flatten, a ``conv_hidden``-unit ReLU layer and the linear head. The R networks run as one
    call: both convolutions are grouped (:class:`RunsConv2d`, groups = R over ``[N, R * C, H, W]``)
    and the two dense layers are a ``MultiAgentMLP`` (``share_params=False``) over ``[N, R, D]``.
    Run r's initial weights are drawn from (seed, run_ids[r]) with the layers' default scheme.
    Pixels may come as float in [0, 1] (acting) or uint8 in 0..255 (the replay storage).
    ``outputs``, ``purpose`` and ``dueling`` as for :class:`QNetwork`.
    """

    def __init__(self, conv_channels: int, conv_hidden: int, maze: WaterMazeConfig,
                 run_ids: list[int], seed: int, *, outputs: int = NUM_ACTIONS,
                 purpose: str = "dqn-init", dueling: bool = False) -> None:
        from torchrl.modules import MultiAgentMLP

        super().__init__()
        R, c = len(run_ids), conv_channels
        self.dueling = dueling
        self.num_runs, self.image_size = R, maze.image_size
        self.conv1 = RunsConv2d(R, 1, c, 4, stride=2, padding=1)  # H -> H // 2
        self.conv2 = RunsConv2d(R, c, 2 * c, 4, stride=2, padding=1)  # -> H // 4
        side = maze.image_size // 2 // 2
        self.mlp = MultiAgentMLP(
            n_agent_inputs=2 * c * side * side,
            n_agent_outputs=outputs + 1 if dueling else outputs,
            n_agents=R,
            centralized=False,
            share_params=False,
            depth=1,
            num_cells=conv_hidden,
            activation_class=nn.ReLU,
        )
        layers = [(self.conv1.weight, self.conv1.bias), (self.conv2.weight, self.conv2.bias)]
        layers += [(layer["weight"], layer["bias"]) for layer in self.mlp.params.values()]
        init_runs(layers, run_generators(seed, run_ids, purpose))

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """Action values [..., R, A] of images [..., R, 1, H, H]."""
        R, H = self.num_runs, self.image_size
        lead = pixels.shape[:-4]
        x = pixels.reshape(-1, R, H, H)  # [N, R * 1, H, H]: the runs are the channel groups
        x = x.contiguous(memory_format=torch.channels_last)  # 1.5-3x faster grouped conv on CPU
        x = 1.0 - (x.float() / 255 if x.dtype == torch.uint8 else x)
        x = torch.relu_(self.conv1(x))
        x = torch.relu_(self.conv2(x))  # [N, R * 2c, H / 4, H / 4]
        out = self.mlp(x.reshape(x.shape[0], R, -1)).view(*lead, R, -1)
        return dueling_q(out) if self.dueling else out
