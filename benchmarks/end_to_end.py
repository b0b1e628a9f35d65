"""End to end: the time of ``pamarm reproduce`` with this project's optimizer and with a stock BoTorch loop.

Runs the whole main job (every experiment, Algorithm 1 at the full budget, the report) twice,
in two processes at the same time (one core each, so both see the same machine load), into
``OUT/ours`` and ``OUT/stock`` (wiped first). The two runs differ only in how Algorithm 1's
optimizer proposes a point once its initial design is done:

* ``ours``: :class:`pamarm.learning.bo.BayesianOptimizer` as shipped (hyperparameters warm-started
  between checkpoint refits, a few acquisition starts seeded by the best points);
* ``stock``: the same class, same Sobol design, same GP specification and output warp, but every
  model-based proposal made by the stock loop of ``bo_overhead.py`` (``fit_gpytorch_mll`` from
  scratch, ``optimize_acqf`` with 10 restarts and 512 raw samples) — the optimizer before its
  speed work. It is passed to :func:`pamarm.experiments.reproduce.reproduce` as Algorithm 1's
  ``optimizer_factory``.

Printed per run: total wall time, and the tuning's split into simulation (rollouts and losses),
optimizer (time in ``ask``) and figures; the other experiments' time is reported as one figure.
The runs propose different points, so their tuning results differ; only the times are compared.

    python benchmarks/end_to_end.py [--iterations 200] [--out DIR] [--json] [--quick]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import shutil
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import torch
from bo_overhead import stock_ask

from pamarm.experiments.reproduce import reproduce
from pamarm.learning.bo import BayesianOptimizer
from pamarm.learning.gp import to_unit
from pamarm.learning.store import RESULT_NAME

OPTIMIZERS = ("ours", "stock")


class StockLoopOptimizer(BayesianOptimizer):
    """:class:`BayesianOptimizer` whose model-based proposals come from a stock BoTorch loop."""

    def _model_point(self, n: int) -> np.ndarray:
        """Unit-cube point (D,) proposed by ``stock_ask`` on the first ``n`` trials (failed ones imputed)."""
        x = stock_ask(
            self.X[:n], self.imputed_y()[:n], self.bounds, self.settings.output_warp, seed=self.seed + n
        )
        return to_unit(x, self.bounds)


def run_one(optimizer: str, out: Path, iterations: int, ilc_iterations: int | None) -> dict[str, Any]:
    """Run ``pamarm reproduce`` into ``out`` (wiped first) with ``optimizer`` (``ilc_iterations`` None:
    the configured ILC budget); its times in seconds."""
    torch.set_num_threads(1)
    shutil.rmtree(out, ignore_errors=True)
    factory = (lambda bounds, seed: StockLoopOptimizer(bounds, seed=seed)) if optimizer == "stock" else None
    result = reproduce(
        out,
        iterations=iterations,
        seed=0,
        optimizer_factory=factory,
        video_size=None,
        ilc_iterations=ilc_iterations,
    )
    times = result["time_s"]
    tune_s = json.loads((out / "tune" / RESULT_NAME).read_text())["time_s"]
    return {
        "total_s": result["total_s"],
        "other_experiments_s": result["total_s"] - times["tune"],
        "tune_s": times["tune"],
        "tune_simulation_s": tune_s["simulation"],
        "tune_optimizer_s": tune_s["optimizer"],
        "tune_figures_s": tune_s["figures"],
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run both, print a table (or one JSON object with ``--json``) and return the results."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=200, help="BO iterations per DoF (default 200)")
    p.add_argument("--out", type=Path, default=Path("results/benchmarks/end_to_end"), help="run folders")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="15 iterations per DoF (one model ask each), no ILC")
    a = p.parse_args(argv)
    iterations = 15 if a.quick else a.iterations
    ilc_iterations = 0 if a.quick else None
    if iterations < 1:
        p.error(f"--iterations must be >= 1, got {iterations}")
    with ProcessPoolExecutor(len(OPTIMIZERS), mp_context=mp.get_context("spawn")) as pool:
        futures = {
            name: pool.submit(run_one, name, a.out / name, iterations, ilc_iterations) for name in OPTIMIZERS
        }
        runs = {name: f.result() for name, f in futures.items()}
    results: dict[str, Any] = {"iterations": iterations, **runs}
    results["ratio_total"] = runs["ours"]["total_s"] / runs["stock"]["total_s"]
    results["ratio_optimizer"] = runs["ours"]["tune_optimizer_s"] / runs["stock"]["tune_optimizer_s"]
    if a.json:
        print(json.dumps(results))
        return results
    print(f"pamarm reproduce, {iterations} iterations per DoF, both runs at once (one core each), seconds")
    keys = list(runs["ours"])
    print(f"{'':<22}" + "".join(f"{name:>12}" for name in OPTIMIZERS))
    for k in keys:
        print(f"{k:<22}" + "".join(f"{runs[name][k]:>12.1f}" for name in OPTIMIZERS))
    print(f"ours / stock: total {results['ratio_total']:.2f}, optimizer {results['ratio_optimizer']:.2f}")
    return results


if __name__ == "__main__":
    main()
