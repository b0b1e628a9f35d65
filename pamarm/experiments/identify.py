"""``pamarm identify LOG... --out DIR``: fit the arm model to episode logs (system identification).

Reads the episode logs (files, or folders of ``*.parquet``: ``pamarm excite`` output or the logs of
``pamarm serve --log-dir``), holds out the episodes whose experiment matches ``--holdout`` (default
``[fit] holdout``: the hitting motion and the held-out chirp), fits the parameters selected by
``--params`` (globs over ``[parameters]`` of ``pamarm/configs/identification.toml``; default all)
starting from ``--arm-config`` (default the packaged arm), and writes into ``--out``:

* ``fitted.toml``: the whole fitted arm configuration (``pamarm --arm-config fitted.toml`` loads it);
* ``result.json``: per parameter start, fitted, change, 1-sigma uncertainty (curvature and sensor
  noise), spread and interval of the equally good optima, determined; losses; held-out prediction
  errors before and after; warnings (strict JSON: null where a figure cannot be computed);
* ``overlay.png``: logged vs simulated (start and fitted) joint angles and pressures of the first
  held-out episode (the first fitted one if none is held out).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.config import ConfigError, to_toml
from pamarm.errors import UsageError
from pamarm.experiments.common import (
    add_config_file,
    add_number,
    add_out_option,
    bounded_int,
    prepare_out,
)
from pamarm.experiments.excite import add_identification_config_option
from pamarm.learning.episodes import Episode, LogRefusedError, read_episode
from pamarm.learning.identification import FitResult, fit
from pamarm.learning.identification_config import (
    IdentificationConfig,
    load_identification_config,
    select,
)
from pamarm.learning.replay import prediction_error, replay
from pamarm.learning.store import RESULT_NAME
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.log import LogError

log = logging.getLogger(__name__)


def log_files(paths: Sequence[Path]) -> list[Path]:
    """The episode logs named by ``paths`` (a folder stands for its ``*.parquet`` files, sorted)."""
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("*.parquet"))
            if not found:
                raise LogError(f"folder {str(path)!r} holds no episode log (*.parquet)")
            files += found
        else:
            files.append(path)
    return files


class MixedArmsError(LogRefusedError):
    """The logs were recorded on different arms (different ``arm_config_hash``)."""


def arms_of(episodes: Sequence[Episode]) -> dict[str | None, list[str]]:
    """The episodes' paths by the arm they were recorded on (:func:`arm_identity`; None: unknown)."""
    arms: dict[str | None, list[str]] = {}
    for e in episodes:
        arms.setdefault(e.arm, []).append(e.path)
    return arms


def finite_or_none(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, inf) replaced by None, so that it is valid JSON."""
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    if isinstance(value, float | np.floating) and not np.isfinite(value):
        return None
    return value


def _pooled_rmse(errors: Sequence[dict[str, float]], episodes: Sequence[Episode], key: str) -> float | None:
    """The RMSE pooled over ``episodes`` (weighted by their rows); None without episodes or on a failure."""
    weights = np.array([e.periods - 1 for e in episodes], dtype=float)
    values = np.array([err[key] for err in errors])
    pooled = float(np.sqrt(np.sum(weights * values**2) / np.sum(weights))) if weights.size else float("nan")
    return pooled if np.isfinite(pooled) else None


def plot_overlay(episode: Episode, start: ArmConfig, fitted: ArmConfig, out_dir: Path) -> Path:
    """Logged vs simulated (start, fitted) joint angles (row 1) and agonist/antagonist pressures (row 2)."""
    t = np.arange(episode.periods) * start.physics.control_period
    runs = {"start": replay(start, episode), "fitted": replay(fitted, episode)}
    fig, axes = new_figure(2, 4, width=16.0, height=6.0, sharex=True)
    for j in range(4):
        ax = axes[0, j]
        ax.plot(t, np.degrees(episode.q[:, j]), "k", lw=1.5, label="logged")
        for (label, run), style in zip(runs.items(), ("C1--", "C0-"), strict=True):
            if run is not None:
                ax.plot(t, np.degrees(run[0][:, j]), style, lw=1.0, label=label)
        ax.set_title(f"{DOF_LABELS[j]} angle")
        ax.set_ylabel("q (deg)")
        ax = axes[1, j]
        for m, side in ((2 * j, "agonist"), (2 * j + 1, "antagonist")):
            ax.plot(t, episode.p[:, m], "k" if side == "agonist" else "0.5", lw=1.5, label=f"logged {side}")
            run = runs["fitted"]
            if run is not None:
                ax.plot(
                    t, run[1][:, m], "C0-" if side == "agonist" else "C2-", lw=1.0, label=f"fitted {side}"
                )
        ax.set_title(f"{DOF_LABELS[j]} pressures")
        ax.set_ylabel("p (bar)")
        ax.set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.suptitle(f"{episode.name}: logged vs simulated")
    return save(fig, out_dir, "overlay")


def _params_table(result: FitResult) -> dict[str, dict[str, Any]]:
    table = {}
    for i, p in enumerate(result.parameters):
        start, fitted = float(result.start[i]), float(result.fitted[i])
        table[p.name] = {
            "unit": p.unit,
            "lo": p.lo,
            "hi": p.hi,
            "start": start,
            "fitted": fitted,
            "change": fitted - start,
            "change_rel": (fitted - start) / start if start != 0 else None,
            "uncertainty": float(result.uncertainty[i]),
            "spread": float(result.spread[i]),
            "interval": [float(v) for v in result.interval[i]],
            "determined": bool(result.determined[i]),
        }
    return table


def identify(
    logs: Sequence[Path],
    out_dir: Path,
    start: ArmConfig,
    config: IdentificationConfig,
    params: Sequence[str] | None = None,
    holdout: Sequence[str] | None = None,
    workers: int | None = 1,
    progress: bool = False,
    mixed_arms: bool = False,
) -> dict[str, Any]:
    """Fit, write ``fitted.toml``, ``result.json``, ``overlay.png`` into ``out_dir``; the result dict.

    Logs recorded on different arms (:func:`arms_of`) are refused unless ``mixed_arms`` (then fitted
    together with a warning); without a held-out episode the held-out figures are None, with a
    warning. Warnings go to the log (stderr) and into the result's ``warnings``.

    Raises:
        LogRefusedError: a log cannot be fitted (the message names the file and the problem).
        MixedArmsError: the logs come from different arms and ``mixed_arms`` is False.
        ConfigError: a pattern of ``params`` matches no declared parameter.
    """
    fit_cfg = config.fit
    patterns = list(fit_cfg.holdout if holdout is None else holdout)
    parameters = select(config.parameters, params)
    episodes = [read_episode(p, start.physics.control_period, fit_cfg.min_periods) for p in log_files(logs)]
    warnings = []
    arms = arms_of(episodes)
    if len(arms) > 1:
        text = f"the logs come from {len(arms)} different arms (arm_config_hash): " + "; ".join(
            f"{identity[:12] if identity else 'unknown'}: {', '.join(paths)}"
            for identity, paths in arms.items()
        )
        if not mixed_arms:
            raise MixedArmsError(f"{text}; fit one arm's logs (or pass --mixed-arms to fit them together)")
        warnings.append(text)
    is_held = [any(fnmatch.fnmatchcase(e.name, pat) for pat in patterns) for e in episodes]
    held = [e for e, h in zip(episodes, is_held, strict=True) if h]
    fitted_on = [e for e, h in zip(episodes, is_held, strict=True) if not h]
    if not held:
        warnings.append(
            f"no episode is held out (none of {[e.name for e in episodes]} matches --holdout {patterns}): "
            "the prediction of unseen episodes is not measured (rmse_start_deg, rmse_fitted_deg null)"
        )
    for text in warnings:
        log.warning(text)
    result = fit(fitted_on, start, parameters, fit_cfg, workers=workers, progress=progress)
    if result.reproduced < 2:
        text = (
            f"the best optimum was reached by {result.reproduced} of {fit_cfg.starts} start(s) (an "
            f"optimum of another start within {fit_cfg.optimum_loss_ratio}x its loss counts): no parameter "
            "is reported determined; raise [fit] starts or generations"
        )
        log.warning(text)
        warnings.append(text)

    changed = ", ".join(f"{p.name} = {v:.6g}" for p, v in zip(parameters, result.fitted, strict=True))
    header = (
        "Arm configuration fitted by `pamarm identify` (pamarm.learning.identification) to\n"
        + "\n".join(f"  {e.path}" for e in fitted_on)
        + f"\nFitted: {changed}"
    )
    toml_path = out_dir / "fitted.toml"
    toml_path.write_text(to_toml(result.config, header))
    load_arm_config(toml_path)  # what --arm-config will read

    before = [prediction_error(start, e) for e in held]
    after = [prediction_error(result.config, e) for e in held]
    overlay = plot_overlay((held or fitted_on)[0], start, result.config, out_dir)
    rmse_start = _pooled_rmse(before, held, "q_rmse_deg")
    rmse_fitted = _pooled_rmse(after, held, "q_rmse_deg")
    out = {
        "warnings": warnings,
        "params": _params_table(result),
        "fitted_episodes": [e.path for e in fitted_on],
        "heldout": {e.name: {"before": b, "after": a} for e, b, a in zip(held, before, after, strict=True)},
        "rmse_start_deg": rmse_start,
        "rmse_fitted_deg": rmse_fitted,
        "rmse_reduction": rmse_start / rmse_fitted
        if rmse_start is not None and rmse_fitted is not None and rmse_fitted > 0
        else None,
        "loss_start": result.loss_start,
        "loss_fitted": result.loss_fitted,
        "start_losses": result.start_losses,
        "optimum_losses": result.optimum_losses.tolist(),
        "reproduced": result.reproduced,
        "evaluations": result.evaluations,
        "files": {"fitted": toml_path, "overlay": overlay, "result": out_dir / RESULT_NAME},
    }
    out = finite_or_none(out)
    (out_dir / RESULT_NAME).write_text(json.dumps(out, indent=1, default=str, allow_nan=False))
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="episode logs or folders of them")
    add_out_option(parser, "runs/identify")
    add_config_file(
        parser, "--arm-config", load_arm_config, "arm configuration the fit starts from", "arm.toml"
    )
    parser.add_argument(
        "--params",
        nargs="+",
        default=None,
        metavar="PATTERN",
        help="globs of the parameters to fit (default all)",
    )
    parser.add_argument(
        "--holdout",
        nargs="+",
        default=None,
        metavar="PATTERN",
        help="experiments not fitted (default [fit] holdout)",
    )
    parser.add_argument(
        "--mixed-arms",
        action="store_true",
        help="fit logs of different arms (different arm_config_hash) together, with a warning "
        "(default: refuse them)",
    )
    add_identification_config_option(parser)
    add_number(parser, "--workers", bounded_int(1, 256), 1, "worker processes for the replays")


def run(args: argparse.Namespace) -> dict[str, Any]:
    config = load_identification_config(args.identification_config)
    try:
        select(config.parameters, args.params)
    except ConfigError as err:
        raise UsageError(str(err)) from None
    start = load_arm_config(args.arm_config)
    out = prepare_out(args.out, args.command, args.force)
    try:
        return identify(
            args.logs, out, start, config, args.params, args.holdout, args.workers, True, args.mixed_arms
        )
    except MixedArmsError as err:
        raise UsageError(str(err)) from None
