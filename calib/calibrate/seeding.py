"""Where the runs start and which seed each run takes: space-filling designs and seed assignment."""
from __future__ import annotations

import math
import warnings
from typing import Sequence

import numpy as np
from scipy.stats import qmc

from ..model.seeds import replicate_seed


def _qmc_engine(cls, d: int, gen: np.random.Generator, **kw):
    try:
        return cls(d, rng=gen, **kw)
    except TypeError:  # scipy < 1.15
        return cls(d, seed=gen, **kw)


def lhs(d: int, n: int, gen: np.random.Generator) -> np.ndarray:
    """``n`` Latin-hypercube points in [-1, 1]^d (none when ``n <= 0``, drawing nothing from ``gen``)."""
    if n <= 0:
        return np.empty((0, d))
    return 2.0 * _qmc_engine(qmc.LatinHypercube, d, gen).random(n) - 1.0


def sobol(d: int, n: int, gen: np.random.Generator) -> np.ndarray:
    """A scrambled Sobol sample of at least ``n`` points (the next power of 2) in [-1, 1]^d."""
    m = int(math.ceil(math.log2(max(n, 2))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return 2.0 * _qmc_engine(qmc.Sobol, d, gen, scramble=True).random_base2(m) - 1.0


def start_design(d: int, n_init: int, one_packing: bool, gen: np.random.Generator) -> tuple[list, list[str]]:
    """The start: a Latin hypercube, plus (when there is room) a replicate of its most central point.

    The replicate takes another seed, so the GP sees the seed noise from the start instead of interpolating it; on
    one packing a replicate would repeat a run, so there is none.
    """
    n_rep = 1 if n_init >= d + 2 and not one_packing else 0
    X0 = list(lhs(d, n_init - n_rep, gen))
    roles = ["initial"] * len(X0)
    if n_rep:
        X0.append(X0[int(np.argmin([np.sum(x ** 2) for x in X0]))])
        roles.append("initial-replicate")
    return X0, roles


def next_seed(used: set[int], seeds: Sequence[int], counter: int, fresh_seeds: bool,
              one_packing: bool) -> tuple[int, int]:
    """The seed for a run at a point whose runs (done or planned) used ``used``, and the new cycle counter.

    A new point takes the next campaign seed in turn; a replicate takes the first of seeds + 1000 k not yet used
    there. ``fresh_seeds``: every run takes the next of seeds + 1000 k; ``one_packing``: always the first seed.
    """
    if one_packing:
        return seeds[0], counter
    if fresh_seeds:
        return replicate_seed(seeds, counter), counter + 1
    if not used:
        return seeds[counter % len(seeds)], counter + 1
    j = 0
    while replicate_seed(seeds, j) in used:
        j += 1
    return replicate_seed(seeds, j), counter
