"""The saturation of the hit in ``pamarm tune``'s result (per DoF, the fraction with |u_raw| >= 1)."""

import numpy as np

from pamarm.control.trace import Trace
from pamarm.experiments.tuning_summary import hit_saturation


def _trace(t: np.ndarray, u_raw: np.ndarray) -> Trace:
    n = t.size
    zeros4, zeros8 = np.zeros((n, 4)), np.zeros((n, 8))
    return Trace(t, zeros4, zeros4, zeros4, zeros4, zeros4, u_raw, np.clip(u_raw, -1, 1), zeros8, zeros8)


def test_hit_saturation_counts_the_hit_samples_at_or_beyond_the_clip() -> None:
    t = np.arange(0.0, 1.0, 0.1)  # 10 samples; the hit holds t = 0.3 .. 0.6 (4 samples)
    u_raw = np.zeros((t.size, 4))
    u_raw[3, 0] = 1.0  # exactly at the clip counts
    u_raw[4:6, 1] = -1.5
    u_raw[3:7, 2] = 2.0
    u_raw[:3, 3] = 5.0  # before the hit: not counted
    u_raw[7:, 3] = -5.0  # after it: not counted
    np.testing.assert_allclose(hit_saturation(_trace(t, u_raw), (0.3, 0.6 + 1e-9)), [0.25, 0.5, 1.0, 0.0])


def test_a_rollout_that_ended_before_the_hit_has_no_saturation() -> None:
    t = np.arange(0.0, 0.3, 0.1)
    assert hit_saturation(_trace(t, np.full((t.size, 4), 3.0)), (0.5, 0.8)) == [None] * 4
