"""Figures of a tuning run: ``fig:mintrace``, ``fig:botrack``, ``fig:pareto`` and the hit's ``u_raw``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from pamarm.control.trace import Trace
from pamarm.experiments.tuning_summary import hit_saturation
from pamarm.learning.analysis import objective_points
from pamarm.learning.pareto import near_front_mask, pareto_front
from pamarm.learning.store import Trial
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.interface import N_DOF

PARETO_ZOOM_REL_TOL = 1.0
"""``fig:pareto`` is zoomed to the trials within a factor 2 of the front."""


def plot_mintrace(min_trace: np.ndarray, out_dir: str | Path, name: str = "mintrace") -> Path:
    """``fig:mintrace``: the (4, N) smallest loss so far per DoF against iteration (1..N), log y."""
    fig, ax = new_figure(width=7.0, height=4.3)
    iterations = np.arange(1, min_trace.shape[1] + 1)
    for dof, trace in enumerate(min_trace):
        ax.plot(iterations, trace, label=DOF_LABELS[dof])
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("minimum objective so far")
    ax.set_title("Minimum overall objective trace")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return save(fig, out_dir, name)


def plot_botrack(manual: Trace, optimized: Trace, out_dir: str | Path, name: str = "botrack") -> Path:
    """``fig:botrack``: desired, manual and optimized joint angles (deg) per DoF against time (s)."""
    fig, axes = new_figure(1, N_DOF, width=16.0, height=4.0)
    for dof, ax in enumerate(axes):
        ax.plot(manual.t, np.rad2deg(manual.q_des[:, dof]), "k--", lw=1.2, label=r"$q^{des}$")
        ax.plot(manual.t, np.rad2deg(manual.q[:, dof]), lw=1.0, label=r"$q^{man}$")
        ax.plot(optimized.t, np.rad2deg(optimized.q[:, dof]), lw=1.0, label=r"$q^{opt}$")
        ax.set_title(DOF_LABELS[dof])
        ax.set_xlabel("time (s)")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("joint angle (deg)")
    axes[0].legend()
    fig.suptitle("Tracking on the fast trajectory: manual vs. Bayesian optimization")
    return save(fig, out_dir, name)


def plot_pareto(trials: Sequence[Trial], out_dir: str | Path, name: str = "pareto") -> Path:
    """``fig:pareto``: per DoF each successful trial at ``(L_pos, L_vel)``, colored by ``p0``, zoomed.

    The view is the bounding box of the trials within :data:`PARETO_ZOOM_REL_TOL` of the front
    (so trials far from it lie outside, as in the paper); the front is drawn as a staircase.
    """
    fig, axes = new_figure(1, N_DOF, width=17.0, height=4.2)
    scatter = None
    for dof, ax in enumerate(axes):
        points, p0 = objective_points(trials, dof)
        ax.set_title(DOF_LABELS[dof])
        ax.set_xlabel(r"$L_{pos}$ (rad$^2$)")
        if len(points) == 0:
            ax.text(0.5, 0.5, "no successful trial", ha="center", va="center", transform=ax.transAxes)
            continue
        front = pareto_front(points)
        scatter = ax.scatter(points[:, 0], points[:, 1], c=p0, cmap="viridis", vmin=0.0, vmax=1.0, s=14)
        ax.step(front[:, 0], front[:, 1], where="post", color="k", lw=1.0, label="Pareto front")
        near = points[near_front_mask(points, PARETO_ZOOM_REL_TOL)]
        lo, hi = near.min(axis=0), near.max(axis=0)
        pad = 0.05 * np.maximum(hi - lo, 1e-12 + 0.05 * hi)
        ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
        ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
        ax.ticklabel_format(style="sci", scilimits=(-2, 3))
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel(r"$L_{vel}$ (rad$^2$/s$^2$)")
    axes[0].legend(loc="upper right")
    if scatter is not None:
        fig.colorbar(scatter, ax=axes[-1], label=r"$p_0$")
    fig.suptitle("Objective space: co-contraction near the Pareto front")
    return save(fig, out_dir, name)


SATURATION_MARGIN_S = (0.2, 0.3)
"""The saturation figure shows the hit with this much before and after it, s."""


def plot_saturation(
    traces: Mapping[str, Trace], hit: tuple[float, float], out_dir: str | Path, name: str = "saturation"
) -> Path:
    """``u_raw`` (before the clip to [-1, 1]) per DoF around the hit ``hit`` (s, shaded grey), one line
    per labelled trace, each with its :func:`hit_saturation` fraction.

    Where ``|u_raw| >= 1`` (shaded red) the co-contraction map (``eq:dpcorr``) is saturated: the
    muscles cannot follow the reference there, whatever the gains; ``L_act`` (``eq:la``) penalizes it.
    """
    lo, hi = hit[0] - SATURATION_MARGIN_S[0], hit[1] + SATURATION_MARGIN_S[1]
    fig, axes = new_figure(1, N_DOF, width=16.0, height=4.0)
    for dof, ax in enumerate(axes):
        for label, trace in traces.items():
            keep = (trace.t >= lo) & (trace.t <= hi)
            fraction = hit_saturation(trace, hit)[dof] or 0.0
            ax.plot(trace.t[keep], trace.u_raw[keep, dof], lw=1.0, label=f"{label} ({100 * fraction:.0f} %)")
        bottom, top = ax.get_ylim()
        bottom, top = min(bottom, -1.2), max(top, 1.2)
        ax.axhspan(1.0, top, color="r", alpha=0.08)
        ax.axhspan(bottom, -1.0, color="r", alpha=0.08)
        ax.axvspan(*hit, color="0.9", zorder=0)
        ax.set(ylim=(bottom, top), title=DOF_LABELS[dof], xlabel="time (s)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel(r"$u_{raw}$")
    fig.suptitle("Controller output before clipping over the hit (grey; legend: fraction saturated)")
    return save(fig, out_dir, name)
