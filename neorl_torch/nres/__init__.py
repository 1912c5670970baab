"""Neural representations of Euclidean space: tile maps and the modalities that feed them."""

from neorl_torch.nres.tile_map import PAPER_RESOLUTIONS, MultiResolutionMap, TileMap

__all__ = ["PAPER_RESOLUTIONS", "MultiResolutionMap", "TileMap"]
