"""The one seed helper: every random thing in calib draws its seed here, so a user seed reproduces a replicate.

LIGGGHTS refuses other seeds for its random streams (particletemplate/sphere, particledistribution/discrete,
insert/pack in templates/pack.in.j2): "It is required that the random seed value is > 10000 and a prime number".
`engine_seed` maps (user seed, stream name) to such a prime deterministically, `rng` gives a numpy Generator for
Python-side randomness, and `replicate_seed` is the rule for the seed of the i-th replicate.
"""
from __future__ import annotations

import hashlib
from typing import Sequence

import numpy as np


def _is_prime(n: int) -> bool:
    if n < 2:
        return False
    if n % 2 == 0:
        return n == 2
    f = 3
    while f * f <= n:
        if n % f == 0:
            return False
        f += 2
    return True


def _digest(seed: int, stream: str) -> int:
    return int.from_bytes(hashlib.sha256(f"{seed}:{stream}".encode()).digest()[:8], "little")


def engine_seed(seed: int, stream: str) -> int:
    """A prime in [10007, ~2e7) determined by (seed, stream): different streams give independent engine seeds."""
    n = 10007 + _digest(seed, stream) % 20_000_000
    while not _is_prime(n):
        n += 1
    return n


def rng(seed: int, stream: str) -> np.random.Generator:
    """A numpy Generator determined by (seed, stream)."""
    return np.random.default_rng(_digest(seed, stream))


def replicate_seed(seeds: Sequence[int], i: int) -> int:
    """The i-th seed of the endless cycle ``seeds``, then ``seeds + 1000``, ``seeds + 2000``, ...: replicate i
    gets a packing of its own once the campaign's seeds are used up."""
    n = len(seeds)
    return seeds[i % n] + 1000 * (i // n)
