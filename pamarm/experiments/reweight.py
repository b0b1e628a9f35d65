"""``pamarm reweight RUN_DIR``: a run's best parameters under new loss weights, without new rollouts.

Every stored trial's scalar loss is recomputed from its stored components
(``L = w_pos L_pos + w_vel L_vel + w_act L_act`` over the DoFs the run scored, ``alg:bo``); the
paper keeps the losses apart for exactly this. Failed trials stay failed. The answer is, per DoF,
the best of the trials that were run: later DoFs were tuned with the earlier DoFs' ``θ_opt`` under
the stored weights, which reweighting cannot change. Weights not given keep their stored value.
Iterations are 0-based.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from pamarm.control.controller import THETA_NAMES
from pamarm.errors import UsageError
from pamarm.experiments.common import add_number, bounded_float
from pamarm.experiments.tuning import stored_control
from pamarm.learning.store import TrialStore
from pamarm.learning.tuning import Weights, WeightsError, check_weights, reweighted, summarize
from pamarm.robot.interface import N_DOF

MAX_WEIGHT = 1e9
"""Largest loss weight the command line accepts (each loss is at most a few rad², so no overflow)."""


def reweight(
    run_dir: str | Path, w_pos: float | None = None, w_vel: float | None = None, w_act: float | None = None
) -> dict[str, Any]:
    """Best trial per DoF of the run in ``run_dir`` under the given weights (None: the stored one).

    Returns:
        ``best_theta`` (per DoF 7 values, None where no trial succeeded), ``best_loss``,
        ``best_iteration`` (-1 where none), ``best_changed`` (per DoF: the best trial differs from
        the one under the stored weights), ``stored_best_iteration``, ``weights``,
        ``stored_weights``, ``theta_names``, ``n_trials``, ``n_failed``, ``run_dir``.
    """
    with TrialStore.open(run_dir, read_only=True) as store:
        config, trials = store.config, store.trials()
    control = stored_control(config)
    old_w = Weights.of(control.weights)
    new_w = old_w.replaced(w_pos, w_vel, w_act)
    include = config["include"]
    manual, iterations = control.manual.array(), config["iterations"]
    old = summarize(trials, manual, iterations)
    new = summarize(reweighted(trials, new_w, include), manual, iterations)
    succeeded = new.best_iteration >= 0
    return {
        "run_dir": str(run_dir),
        "weights": new_w._asdict(),
        "stored_weights": old_w._asdict(),
        "theta_names": list(THETA_NAMES),
        "best_theta": [new.theta_opt[i].tolist() if succeeded[i] else None for i in range(N_DOF)],
        "best_loss": [float(new.best_loss[i]) if succeeded[i] else None for i in range(N_DOF)],
        "best_iteration": new.best_iteration.tolist(),
        "stored_best_iteration": old.best_iteration.tolist(),
        "best_changed": (new.best_iteration != old.best_iteration).tolist(),
        "n_trials": [sum(t.dof == i for t in trials) for i in range(N_DOF)],
        "n_failed": [sum(t.dof == i and t.failed for t in trials) for i in range(N_DOF)],
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a run directory made by `pamarm tune`")
    for name, unit in (("pos", "1"), ("vel", "s^2"), ("act", "rad^2")):
        add_number(
            parser,
            f"--w-{name}",
            bounded_float(0.0, MAX_WEIGHT, unit),
            None,
            f"weight of L_{name} (default: the stored one)",
        )


def run(args: argparse.Namespace) -> dict[str, Any]:
    try:
        if None not in (args.w_pos, args.w_vel, args.w_act):  # refused before the run is read
            check_weights(args.w_pos, args.w_vel, args.w_act)
        return reweight(args.run_dir, args.w_pos, args.w_vel, args.w_act)
    except WeightsError as err:  # e.g. --w-pos 0 --w-vel 0 --w-act 0: a usage error (exit 2)
        raise UsageError(f"--w-pos/--w-vel/--w-act: {err}") from None
