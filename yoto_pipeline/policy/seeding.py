"""Seeds derived from names: every random draw of training comes from (task, stage, method, seed, ...),
so the same spec, data and seed give the same weights, and a resumed run draws what the
uninterrupted one would have drawn at the same step."""
from __future__ import annotations

import hashlib

import numpy as np


def _digest(*parts: object) -> bytes:
    return hashlib.sha256("\x1f".join(str(p) for p in parts).encode()).digest()


def seed_words(*parts: object) -> list[int]:
    """Four 32-bit words for np.random.default_rng / SeedSequence."""
    d = _digest(*parts)
    return [int.from_bytes(d[i:i + 4], "little") for i in range(0, 16, 4)]


def seed_int(*parts: object) -> int:
    """A 63-bit seed for torch.Generator.manual_seed / torch.manual_seed."""
    return int.from_bytes(_digest(*parts)[:8], "little") & ((1 << 63) - 1)


def rng(*parts: object) -> np.random.Generator:
    return np.random.default_rng(seed_words(*parts))
