"""Shared figure helpers: a headless matplotlib backend and one way to save figures."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

DOF_LABELS = ("DoF1", "DoF2", "DoF3", "DoF4")


def new_figure(nrows: int = 1, ncols: int = 1, width: float = 8.0, height: float = 5.0, **kwargs):  # type: ignore[no-untyped-def]
    """``(fig, axes)`` with a size in inches; ``axes`` is squeezed as in ``plt.subplots``."""
    return plt.subplots(nrows, ncols, figsize=(width, height), **kwargs)


def save(fig: Figure, out_dir: str | Path, name: str) -> Path:
    """Write ``fig`` to ``out_dir/name.png`` (creating the folder), close it, return the path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
