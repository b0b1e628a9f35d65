"""Seed derivation: every random stream of a run is a pure function of the run seed and a key."""

from __future__ import annotations

import numpy as np

from pamarm.robot.interface import check_seed


def derived_seed(seed: int, *key: int) -> int:
    """A seed that is a pure function of ``seed`` and the integers ``key`` (``SeedSequence``).

    ``seed`` must lie in the one seed range ``[0, SEED_MAX]`` (:data:`pamarm.robot.interface.SEED_MAX`);
    the result is a 31-bit integer, inside that range (the bit dropped keeps every stream derived so
    far unchanged). Distinct keys give statistically independent streams; nothing reads global RNG state.

    Raises:
        ValueError: ``seed`` outside the seed range.
    """
    check_seed(seed)
    return int(np.random.SeedSequence([seed, *key]).generate_state(1)[0] >> 1)
