"""Counter-based random numbers per run: reproducible whatever runs share a batch.

A run's draws depend only on its key and a step counter, never on the other runs batched with
it, so run r gives the same results alone, in a batch of 20, or split across processes. The
mixing function is the 32-bit "lowbias32" integer hash (Chris Wellons, hash-prospector), applied
to all runs at once with numpy's wrapping uint32 arithmetic.
"""

from __future__ import annotations

import numpy as np
import torch

_M32 = 0xFFFFFFFF


def _mix32(x: np.ndarray) -> np.ndarray:
    """lowbias32 on uint32 arrays (numpy's uint32 arithmetic wraps modulo 2^32, as intended)."""
    x = x ^ (x >> np.uint32(16))
    x = x * np.uint32(0x7FEB352D)
    x = x ^ (x >> np.uint32(15))
    x = x * np.uint32(0x846CA68B)
    return x ^ (x >> np.uint32(16))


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
    """Draw n uniforms in [0, 1) per run for step ``counter``.

    Args:
        keys (LongTensor, [R]): run keys from :func:`run_keys`.
        counter (int): step counter, >= 0; each value gives fresh draws.
        n (int): draws per run.

    Returns:
        Tensor, [R, n] float64.
    """
    with np.errstate(over="ignore"):
        c = _mix32(np.uint32((counter * 0x9E3779B9 + 0x632BE5AB) & _M32))
        h = _mix32(keys.numpy().astype(np.uint32) ^ c)  # [R]
        lanes = (np.arange(n, dtype=np.uint32) * np.uint32(0x85EBCA6B)) + np.uint32(0x27D4EB2F)
        x = _mix32(h[:, None] ^ lanes[None, :])
    return torch.from_numpy(x.astype(np.float64) * (1.0 / 4294967296.0))
