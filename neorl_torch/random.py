"""Counter-based random numbers per run: reproducible whatever runs share a batch.

A run's draws depend only on its key and a step counter, never on the other runs batched with
it, so run r gives the same results alone, in a batch of 20, or split across processes. The
mixing function is the 32-bit "lowbias32" integer hash (Chris Wellons, hash-prospector), applied
in int64 arithmetic so that torch's integer ops can evaluate it for all runs at once.
"""

from __future__ import annotations

import numpy as np
import torch

_M32 = 0xFFFFFFFF


def _mix32(x: torch.Tensor) -> torch.Tensor:
    """lowbias32 on int64 values in [0, 2^32) (products wrap modulo 2^64, the low bits hold)."""
    x = x ^ (x >> 16)
    x = (x * 0x7FEB352D) & _M32
    x = x ^ (x >> 15)
    x = (x * 0x846CA68B) & _M32
    return x ^ (x >> 16)


def run_keys(seed: int, run_ids: torch.Tensor | list[int], purpose: str = "") -> torch.Tensor:
    """One 32-bit key per run, from ``SeedSequence(seed, spawn_key=(run_id, purpose))``.

    Returns:
        LongTensor [R] of keys in [0, 2^32).
    """
    tag = int.from_bytes(purpose.encode()[:8].ljust(8, b"\0"), "little") & 0x7FFFFFFF
    ids = [int(i) for i in run_ids]
    keys = [
        int(np.random.SeedSequence(seed, spawn_key=(i, tag)).generate_state(1, np.uint32)[0])
        for i in ids
    ]
    return torch.tensor(keys, dtype=torch.long)


def uniform(keys: torch.Tensor, counter: int, n: int) -> torch.Tensor:
    """n uniform draws in [0, 1) per run for step ``counter``.

    Args:
        keys (LongTensor, [R]): run keys from :func:`run_keys`.
        counter (int): step counter, >= 0; each value gives fresh draws.
        n (int): draws per run.

    Returns:
        Tensor, [R, n] float64.
    """
    c = _mix32(torch.tensor((counter * 0x9E3779B9 + 0x632BE5AB) & _M32, dtype=torch.long))
    h = _mix32(keys ^ c)  # [R]
    lanes = (torch.arange(n, dtype=torch.long) * 0x85EBCA6B + 0x27D4EB2F) & _M32
    x = _mix32(h.unsqueeze(-1) ^ lanes)
    return x.to(torch.float64) * (1.0 / 4294967296.0)
