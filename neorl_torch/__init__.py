"""neorl-torch: neoRL navigation agents and comparison studies on WaterWorld."""

__version__ = "0.1.0"
