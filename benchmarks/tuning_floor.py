"""How low can the hitting-motion RMSE go with this controller? A long CMA-ES search in a wider box.

The target is an optimized RMSE of at most 0.6x the manual one. This benchmark measures what
the controller family of the paper (``eq:compfb`` + ``eq:compff`` + ``eq:dpcorr``, seven
parameters per DoF) can reach at all on the simulated arm, independently of BO's budget and of
``θ_lim``: per DoF, CMA-ES (the ``cma`` package) minimizes the position loss ``L_pos`` plus the
configured ``w_act L_act`` (``w_vel = 0``: RMSE is the target) over a box ``--widen`` times
``θ_lim``'s upper gains (``p0`` stays in [0, 1]), starting at a tuning run's ``θ_opt``, for
``--budget`` rollouts. The other DoFs run that run's ``θ_opt`` on the run's arm configuration
and every rollout uses the run's evaluation noise seed, so the objective is deterministic and the
RMSEs are those of the run's ``tab:perfcomp`` (``RMSE optimized`` = BO's ``θ_opt``, all DoFs tuned).

Printed per DoF: RMSE with ``θ_man``, with BO's ``θ_opt``, at the best point CMA-ES found (by
its objective) and that RMSE's ratio to the manual one; a figure of the best point's RMSE
against the manual, BO and 0.6x-manual levels. CMA-ES searches locally around ``θ_opt``
(``sigma0`` = 0.1 of the wider box), so its best is an upper bound on the family's floor.

    python benchmarks/tuning_floor.py [--run RUN_DIR] [--budget 600] [--widen 3] [--json] [--quick]
"""

from __future__ import annotations

import argparse
import functools
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import cma
import numpy as np

from pamarm.config import from_dict
from pamarm.control.batch import BatchRollout
from pamarm.control.controller import P0, THETA_NAMES
from pamarm.control.params import ControlConfig
from pamarm.experiments.tuning import make_problem, stored_control
from pamarm.learning.imputation import impute_failed
from pamarm.learning.losses import losses, rmse_deg, tuning_loss
from pamarm.learning.seeding import derived_seed
from pamarm.learning.store import TrialStore
from pamarm.learning.tuning import summarize
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.arm_config import ArmConfig
from pamarm.robot.interface import N_DOF
from pamarm.robot.sim import SimulatedArm

TARGET_RATIO = 0.6
"""The target: optimized RMSE at most this times the manual RMSE."""


def search(
    dof: int,
    control: ControlConfig,
    arm: ArmConfig,
    theta_opt: np.ndarray,
    seed: int,
    budget: int,
    widen: float,
) -> dict[str, Any]:
    """CMA-ES on DoF ``dof``'s parameters; RMSEs (deg) of ``θ_man``, ``θ_opt`` and the best found."""
    problem = make_problem(control, arm, 1, 0)
    lower, upper = problem.lower[dof], problem.upper[dof].copy()
    upper[:P0] *= widen
    w_act = problem.weights[2]
    robot = functools.partial(SimulatedArm, arm)
    with BatchRollout(robot, problem.reference, monitor_factory=control.safety.monitor) as batch:

        def rmse_and_loss(theta_dof: np.ndarray, base: np.ndarray) -> tuple[float, float]:
            theta = base.copy()
            theta[dof] = theta_dof
            (trace,) = batch.run([theta], [seed])
            if trace.aborted or trace.t.size == 0:
                return math.inf, math.inf
            return float(rmse_deg(trace)[dof]), tuning_loss(losses(trace), dof, 1.0, 0.0, w_act)

        rmse_manual, _ = rmse_and_loss(problem.theta_manual[dof], problem.theta_manual)
        rmse_bo, loss_bo = rmse_and_loss(theta_opt[dof], theta_opt)
        scale = upper - lower
        options = {"bounds": [0.0, 1.0], "seed": derived_seed(seed, dof) + 1, "verbose": -9}  # cma: 0 = clock
        es = cma.CMAEvolutionStrategy((theta_opt[dof] - lower) / scale, 0.1, options)
        best = (rmse_bo, loss_bo, theta_opt[dof])  # the search starts at BO's θ_opt
        curve: list[float] = []
        history: list[float] = []  # every loss so far, NaN for a failed rollout
        while len(curve) < budget:
            unit = np.array(es.ask())
            evaluated = unit[: budget - len(curve)]
            for u in evaluated:
                rmse, loss = rmse_and_loss(lower + u * scale, theta_opt)
                history.append(loss if math.isfinite(loss) else math.nan)
                if loss < best[1]:
                    best = (rmse, loss, lower + u * scale)
                curve.append(best[0])
            if len(evaluated) == len(unit):  # a whole population: tell CMA-ES
                es.tell(list(unit), list(impute_failed(np.array(history), fallback=1.0)[-len(unit) :]))
    return {
        "rmse_manual_deg": rmse_manual,
        "rmse_bo_deg": rmse_bo,
        "rmse_floor_deg": best[0],
        "floor_over_manual": best[0] / rmse_manual,
        "bo_over_manual": rmse_bo / rmse_manual,
        "theta_floor": dict(zip(THETA_NAMES, best[2].round(5).tolist(), strict=True)),
        "curve": curve,
    }


def plot(results: dict[int, dict[str, Any]], out: Path) -> Path:
    fig, axes = new_figure(1, len(results), width=4 * len(results), height=3.6, squeeze=False)
    for ax, (dof, r) in zip(axes[0], results.items(), strict=True):
        ax.plot(np.arange(1, len(r["curve"]) + 1), r["curve"], label="CMA-ES best point")
        ax.axhline(r["rmse_manual_deg"], color="k", ls="--", label="manual")
        ax.axhline(r["rmse_bo_deg"], color="C1", ls="-.", label="BO θ_opt")
        ax.axhline(TARGET_RATIO * r["rmse_manual_deg"], color="C3", ls=":", label="0.6 x manual")
        ax.set(xlabel="rollout", ylabel="RMSE [deg]", title=DOF_LABELS[dof], xscale="log")
        ax.legend(fontsize=7)
    return save(fig, out, "tuning_floor")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Search every DoF (in parallel), print the table (or JSON with ``--json``) and return it."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, default=Path("results/reproduce/tune"), help="a tuning run directory")
    p.add_argument("--budget", type=int, default=600, help="CMA-ES rollouts per DoF")
    p.add_argument("--widen", type=float, default=3.0, help="factor on θ_lim's upper gains")
    p.add_argument(
        "--dofs",
        type=int,
        nargs="+",
        choices=range(1, N_DOF + 1),
        default=list(range(1, N_DOF + 1)),
        help="DoFs, 1-based",
    )
    p.add_argument("--workers", type=int, default=2, help="processes (one DoF each)")
    p.add_argument("--out", type=Path, default=Path("results/benchmarks"), help="figure folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="DoF4 only, 8 rollouts")
    a = p.parse_args(argv)
    if a.quick:
        a.budget, a.dofs = 8, [4]
    if a.budget < 1 or a.widen < 1.0:
        p.error(f"--budget must be >= 1 and --widen >= 1, got {a.budget} and {a.widen}")
    with TrialStore.open(a.run, read_only=True) as store:
        control, arm = stored_control(store.config), from_dict(ArmConfig, store.config["arm"])
        iterations = store.config["iterations"]
        theta_opt = summarize(store.trials(), control.manual.array(), iterations).theta_opt
        seed = make_problem(control, arm, iterations, store.seed).evaluation_seed
    with ProcessPoolExecutor(a.workers) as pool:
        args = (control, arm, theta_opt, seed, a.budget, a.widen)
        futures = {d - 1: pool.submit(search, d - 1, *args) for d in a.dofs}
        results = {d: f.result() for d, f in futures.items()}
    summary = {
        "run": str(a.run),
        "budget": a.budget,
        "widen": a.widen,
        "dofs": {DOF_LABELS[d]: {k: v for k, v in r.items() if k != "curve"} for d, r in results.items()},
        "figure": str(plot(results, a.out)),
    }
    if a.json:
        print(json.dumps(summary))
        return summary
    print(f"RMSE floor of the controller, CMA-ES {a.budget} rollouts per DoF, gains up to {a.widen}x θ_lim")
    print(f"{'DoF':<6}{'manual':>9}{'BO':>9}{'floor':>9}{'BO/man':>9}{'floor/man':>11}")
    for d, r in results.items():
        print(
            f"{DOF_LABELS[d]:<6}{r['rmse_manual_deg']:>9.3f}{r['rmse_bo_deg']:>9.3f}{r['rmse_floor_deg']:>9.3f}"
            f"{r['bo_over_manual']:>9.2f}{r['floor_over_manual']:>11.2f}"
        )
    print(f"figure: {summary['figure']}")
    return summary


if __name__ == "__main__":
    main()
