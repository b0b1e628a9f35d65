"""The paper's published numbers, each with its unit and the label of the figure or table it comes from.

The one source for every comparison with the paper (the report, the ``tune`` summary and table,
the tests). Per-DoF values are ordered DoF1..DoF4.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Published:
    """One published number: ``value`` in ``unit``, from paper label ``label``.

    ``relation`` says how the paper states it (``≈`` approximately, ``≤`` at most).
    """

    value: float
    unit: str
    label: str
    relation: str = "≈"

    def __str__(self) -> str:
        return f"{self.relation} {self.value:g} ({self.label})"


STEP_TIME_S = Published(0.25, "s", "fig:step", "≤")
"""A 3 bar pressure step from the minimum "can be reached within approximately 250 ms"."""
STEP_TARGET_BAR = 3.0
"""The pressure of that step (``fig:step``), bar gauge."""
TOOL_SPEED_PEAK = Published(12.0, "m/s", "fig:highvelacc")
TOOL_ACCEL_PEAK = Published(200.0, "m/s²", "fig:highvelacc")
DOF3_SPEED_PEAK = Published(1400.0, "deg/s", "fig:highvelacc")
DOF3_ACCEL_PEAK = Published(28000.0, "deg/s²", "fig:highvelacc")

RMSE_MANUAL_DEG = (12.08, 11.06, 7.22, 3.47)
"""``tab:perfcomp``, RMSE with ``θ_man`` per DoF (the table gives no unit; read as degrees)."""
RMSE_OPTIMIZED_DEG = (3.29, 2.00, 3.74, 2.11)
"""``tab:perfcomp``, RMSE with ``θ_opt`` per DoF, degrees."""
P0_BAND = ((0.9, 1.0), (0.5, 0.7), (0.2, 0.5), (0.6, 0.9))
"""``fig:pareto``: the dominant ``p0`` range (normalized, [0, 1]) close to the Pareto front, per DoF."""
