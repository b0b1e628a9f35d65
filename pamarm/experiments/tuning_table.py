"""``tab:perfcomp`` of a tuning run: RMSE with ``θ_man`` and ``θ_opt`` per DoF, beside the paper's."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pamarm.experiments import paper
from pamarm.plots import DOF_LABELS


def write_perfcomp(
    rmse_manual: np.ndarray, rmse_optimized: np.ndarray, out_dir: str | Path, name: str = "perfcomp"
) -> Path:
    """Write ``out_dir/name.md``: RMSE (deg) manual vs optimized, (4,) each, per DoF beside the paper's."""
    lines = [
        "| DoF | RMSE manual (deg) | RMSE optimized (deg) | paper manual | paper optimized |",
        "|---|---|---|---|---|",
    ]
    for dof, label in enumerate(DOF_LABELS):
        lines.append(
            f"| {label} | {rmse_manual[dof]:.2f} | {rmse_optimized[dof]:.2f} | "
            f"{paper.RMSE_MANUAL_DEG[dof]:.2f} | {paper.RMSE_OPTIMIZED_DEG[dof]:.2f} |"
        )
    path = Path(out_dir) / f"{name}.md"
    path.write_text("\n".join(lines) + "\n")
    return path
