"""Seed derivation: every random stream of a run is a pure function of the run seed and a key."""

from __future__ import annotations

import numpy as np


def derived_seed(seed: int, *key: int) -> int:
    """A 31-bit seed that is a pure function of ``seed`` and the integers ``key`` (``SeedSequence``).

    Distinct keys give statistically independent streams; nothing reads global RNG state.
    """
    return int(np.random.SeedSequence([seed, *key]).generate_state(1)[0] >> 1)
