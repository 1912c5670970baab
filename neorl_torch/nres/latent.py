"""Latent-space NRES: neoRL navigating the latent space of an encoder.

A researcher brings an encoder (any ``torch.nn.Module`` mapping an observation batch to a latent
batch ``[N, d]``). :class:`LatentModality` picks a pair of latent dimensions as one 2-D Euclidean
space, tiles it at the usual resolutions and becomes an ordinary modality: the OVF layer and the
agent do not know the difference. Tile bounds come from a calibration batch (robust quantiles)
and are then frozen, so that a tile keeps its meaning while the OVFs learn. The encoder is never
trained by TD learning: it runs under ``torch.no_grad``, in eval mode, on its own device.

Desire in a latent space comes from one of two sources:

- ``"elements"``: the encoder also embeds each element of interest (the same encoder applied to
  an element's observation, under ``element_key`` as ``[B, E, ...]`` with rewards under
  ``element_reward_key`` ``[B, E]``); the element's latent point carries its reward, as in PC;
- ``"anticipated"``: a per-tile estimate of the reward received on arriving in the tile, learned
  by the agent (:meth:`neorl_torch.agent.policy.NeoRLAgent.anticipated_reward`): the neoRL reading
  of "anticipated reward" when nothing in the observation marks the goal.

Several pairs of dimensions combine like several modalities (:func:`latent_modalities`).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn

from neorl_torch import keys
from neorl_torch.nres.modalities import Modality, _check_desire_source, _SelfMotion
from neorl_torch.nres.tile_map import PAPER_RESOLUTIONS, MultiResolutionMap


class LatentModality(_SelfMotion, Modality):
    """One pair of an encoder's latent dimensions as an NRES modality (one stream).

    Args:
        encoder (nn.Module): observations ``[N, ...]`` -> latents ``[N, d]``; never trained here.
        dims (pair of int): the latent dimensions that make the 2-D space.
        observation_key (str): TensorDict key of the observation the encoder reads.
        resolutions (sequence of int): tile map resolutions.
        bounds (pair of pairs, optional): fixed tile bounds ``((lo_x, lo_y), (hi_x, hi_y))``;
            without them, call :meth:`calibrate` before use.
        quantiles (pair of float): calibration puts the bounds at these quantiles of the
            calibration batch (robust to outliers); points beyond them land in border tiles.
        margin (float): widen calibrated bounds by this fraction of their span on each side.
        desire_source (str): ``"anticipated"`` or ``"elements"`` (see the module docstring).
        element_key, element_reward_key (str): keys of element observations ``[B, E, ...]`` and
            their rewards ``[B, E]`` (for ``desire_source="elements"``).
        latent_width (int, optional): expected d; checked on every encoding.
        name (str, optional): modality name (default ``latent_<i>_<j>``).
        cache (dict, optional): encodings shared by modalities on the same encoder (see
            :func:`latent_modalities`), so one observation is encoded once, not once per pair.
        velocity_resolutions, velocity_range, velocity_tiles: the agent's own velocity
            (``"agent_velocity"``, px/s) as extra maps, as for
            :class:`~neorl_torch.nres.modalities.PlaceCells`: self-motion is not in one frame,
            so an inertial agent needs it beside the latent point; ``velocity_tiles`` crosses
            the latent tiles with V x V velocity tiles (built once the bounds are fixed).
    """

    def __init__(
        self,
        encoder: nn.Module,
        dims: Sequence[int] = (0, 1),
        observation_key: str = "pixels",
        resolutions: Sequence[int] = PAPER_RESOLUTIONS,
        bounds: Sequence[Sequence[float]] | None = None,
        quantiles: Sequence[float] = (0.01, 0.99),
        margin: float = 0.0,
        desire_source: str = "anticipated",
        element_key: str = "element_observation",
        element_reward_key: str = "element_reward",
        latent_width: int | None = None,
        name: str | None = None,
        cache: dict | None = None,
        velocity_resolutions: Sequence[int] | None = None,
        velocity_range: float = 1000.0,
        velocity_tiles: int | None = None,
    ) -> None:
        if not isinstance(encoder, nn.Module):
            raise ValueError(f"encoder must be a torch.nn.Module, got {type(encoder).__name__}")
        dims = tuple(dims)
        if (
            len(dims) != 2
            or any(not isinstance(d, int) or d < 0 for d in dims)
            or dims[0] == dims[1]
        ):
            raise ValueError(f"dims must be two distinct non-negative integers, got dims={dims!r}")
        if latent_width is not None and max(dims) >= latent_width:
            raise ValueError(
                f"dims={dims} is out of range for a latent of width {latent_width} "
                f"(allowed 0 .. {latent_width - 1})"
            )
        q_lo, q_hi = quantiles
        if not 0 <= q_lo < q_hi <= 1:
            raise ValueError(f"quantiles must satisfy 0 <= lo < hi <= 1, got {tuple(quantiles)}")
        if not margin >= 0:
            raise ValueError(f"margin must be >= 0, got margin={margin!r}")
        self.encoder = encoder.eval()
        for p in self.encoder.parameters():
            p.requires_grad_(False)
        self.dims = dims
        self.observation_key = observation_key
        self.resolutions = tuple(resolutions)
        self.quantiles = (float(q_lo), float(q_hi))
        self.margin = float(margin)
        self.desire_source = _check_desire_source(desire_source)
        self.element_key, self.element_reward_key = element_key, element_reward_key
        self.latent_width = latent_width
        self.name = name or f"latent_{dims[0]}_{dims[1]}"
        self._cache = {} if cache is None else cache
        self._velocity = (velocity_resolutions, velocity_range, velocity_tiles)
        self.navigation_map: MultiResolutionMap | None = None  # type: ignore[assignment]
        self.extra_maps = ()
        if bounds is not None:
            lo, hi = bounds
            self.set_bounds(lo, hi)

    def set_bounds(self, lo: Sequence[float], hi: Sequence[float]) -> MultiResolutionMap:
        """Fix the tile bounds (and build the velocity maps, which cross the tiles)."""
        self.navigation_map = MultiResolutionMap(self.resolutions, lo, hi)
        self._init_velocity(*self._velocity)
        return self.navigation_map

    # ------------------------------------------------------------------ encoding
    @property
    def device(self) -> torch.device:
        """The encoder's device (inputs are moved there)."""
        for p in self.encoder.parameters():
            return p.device
        for b in self.encoder.buffers():
            return b.device
        return torch.device("cpu")

    @torch.no_grad()
    def encode(self, observations: torch.Tensor, batch_dims: int) -> torch.Tensor:
        """Latents of observations with ``batch_dims`` leading batch dimensions.

        Returns:
            Tensor, [*batch, d] float32 on the CPU; a wrong width or a non-finite value raises
            ``ValueError``.
        """
        # Keyed by the tensor object itself (held, so its memory cannot be reused meanwhile) and
        # its version counter (bumped by any in-place change).
        key = (id(observations), observations._version, batch_dims)
        hit = self._cache.get(key)
        if hit is not None and hit[0] is observations:
            return hit[1]
        batch = observations.shape[:batch_dims]
        flat = observations.reshape(-1, *observations.shape[batch_dims:]).to(self.device)
        if flat.shape[0] == 1:
            # torch's CPU convolutions take another path for a batch of one, whose results differ
            # in the last bits (~1e-7) from the same frame in any larger batch; encoded as a pair,
            # a frame gets the same latent alone as in a batch, so run r of a chunk equals run r
            # alone (and a rerun in other chunks equals the first run).
            latent = self.encoder(torch.cat([flat, flat]))[:1]
        else:
            latent = self.encoder(flat)
        if latent.dim() != 2 or latent.shape[0] != flat.shape[0]:
            raise ValueError(
                f"encoder must map [N, ...] to a latent [N, d], got shape {tuple(latent.shape)} "
                f"for N={flat.shape[0]}"
            )
        width = latent.shape[1]
        if self.latent_width is not None and width != self.latent_width:
            raise ValueError(f"latent width must be {self.latent_width}, the encoder gave {width}")
        if max(self.dims) >= width:
            raise ValueError(
                f"dims={self.dims} is out of range for a latent of width {width} "
                f"(allowed 0 .. {width - 1})"
            )
        if not torch.isfinite(latent).all():
            raise ValueError("the encoder produced a non-finite latent (NaN or inf)")
        latent = latent.float().cpu().reshape(*batch, width)
        if len(self._cache) >= 4:  # the few observations of one step or one batch
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = (observations, latent)
        return latent

    def calibrate(self, observations: torch.Tensor) -> MultiResolutionMap:
        """Fix the tile bounds from a calibration batch ``[N, ...]`` and freeze them.

        Raises:
            ValueError: if the bounds are already fixed (tiles must keep their meaning), or the
                calibration batch gives an empty range.
        """
        if self.navigation_map is not None:
            raise ValueError(
                f"{self.name}: tile bounds are frozen ({self.navigation_map.lo.tolist()} .. "
                f"{self.navigation_map.hi.tolist()}); build a new modality to calibrate again"
            )
        points = self.encode(observations, 1)[:, list(self.dims)].double()
        lo = torch.quantile(points, self.quantiles[0], dim=0)
        hi = torch.quantile(points, self.quantiles[1], dim=0)
        if not (hi > lo).all():
            raise ValueError(
                f"{self.name}: calibration gave an empty range lo={lo.tolist()} hi={hi.tolist()}"
            )
        span = hi - lo
        return self.set_bounds(
            (lo - self.margin * span).tolist(), (hi + self.margin * span).tolist()
        )

    def _require_map(self) -> None:
        if self.navigation_map is None:
            raise ValueError(f"{self.name}: call calibrate(observations) or pass bounds first")

    # ------------------------------------------------------------------ Modality
    @property
    def num_streams(self) -> int:
        """One stream: the observation's latent point."""
        return 1

    @property
    def in_keys(self) -> tuple[str, ...]:
        """The observation, board resets, velocity (for velocity maps), element observations."""
        extra = (
            (self.element_key, self.element_reward_key)
            if self.desire_source == "elements"
            else ()
        )
        motion = (keys.AGENT_VELOCITY,) if any(v is not None for v in self._velocity[::2]) else ()
        return (self.observation_key, keys.BOARD_RESET, *motion, *extra)

    def navigation_points(self, state: TensorDictBase) -> torch.Tensor:
        """The latent pair of the observation, [B*, 1, 2]."""
        self._require_map()
        latent = self.encode(state.get(self.observation_key), state.batch_dims)
        return latent[..., list(self.dims)].unsqueeze(-2)

    def next_navigation_points(
        self, state: TensorDictBase, next_state: TensorDictBase
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The latent pair where the step arrived (the pre-restart observation if reported)."""
        self._require_map()
        observation, valid = self.arrival(next_state, self.observation_key)
        latent = self.encode(observation, next_state.batch_dims)
        return latent[..., list(self.dims)].unsqueeze(-2), valid.unsqueeze(-1)

    def desire(
        self, state: TensorDictBase, desire_by_kind: torch.Tensor,
        aversion_radius: float | None = None, aversion_balance: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Element desire: each element's latent point carries its reward times desire[:, 0]."""
        if aversion_radius is not None or aversion_balance:
            raise ValueError(
                f"{self.name}: the aversion options are not implemented for a latent modality; "
                f"got aversion_radius={aversion_radius!r}, aversion_balance={aversion_balance!r}"
            )
        self._require_map()
        elements = self.encode(state.get(self.element_key), 2)[..., list(self.dims)]  # [R, E, 2]
        reward = state.get(self.element_reward_key).to(torch.float32)  # [R, E]
        tiles, shares = self.navigation_map.element_tiles(elements)  # [R, E, D']
        R = elements.shape[0]
        weights = shares * (reward * desire_by_kind[:, :1]).unsqueeze(-1)
        return tiles.reshape(R, 1, -1), weights.reshape(R, 1, -1)


def latent_modalities(
    encoder: nn.Module, pairs: Sequence[Sequence[int]], **kwargs: object
) -> list[LatentModality]:
    """One :class:`LatentModality` per pair of latent dimensions, all on the same encoder.

    The modalities share one encoding cache: an observation is encoded once for all pairs.
    """
    cache: dict = {}
    return [LatentModality(encoder, dims=pair, cache=cache, **kwargs) for pair in pairs]


class CoordinateEncoder(nn.Module):
    """Pass coordinates through as the latent (an identity-like encoder, for tests and demos)."""

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """[N, d] -> [N, d] float32."""
        return points.float()
