"""``pamarm study``: Algorithm 1 (``alg:bo``) for many seeds, and its statistics over the seeds.

Each seed ``s`` is one ``pamarm tune`` run (:func:`~pamarm.experiments.tuning.run_tuning`,
sequential as the algorithm requires) in ``DIR/seed_<s>``; seeds are independent and run side by
side on ``--workers`` processes (``--backend process``, spawned, one torch thread each) or as Ray
tasks (``--backend ray``, on a local instance or the cluster at ``--ray-address``). Running the
study again skips the seeds that finished (their ``result.json`` exists) and resumes the others
from their stored trials; a seed's stored configuration must equal the requested one.

A study folder's table and figure cover every finished seed in it, not only this invocation's:
a rerun with a subset of the seeds (or new ones) merges them with the seeds already stored in
``DIR/seed_<s>``; a stored seed whose configuration differs from the requested one is refused
(:class:`~pamarm.learning.store.StoreError`), so one ``study.md`` never mixes configurations.
``--seeds`` takes ASCII digits only, and at most :data:`MAX_SEEDS` seeds per study.

Written into ``DIR``:

* ``study.md``: ``tab:perfcomp`` as median and interquartile range over the seeds per DoF (manual
  and optimized RMSE), how many seeds show the tenfold drop of the minimum objective within
  :data:`~pamarm.learning.study.TENFOLD_WITHIN` iterations, and each seed's ``p0`` band near the
  Pareto front (``fig:pareto``);
* ``mintrace.png`` (``fig:mintrace`` over seeds): the minimum objective per DoF, median line and
  interquartile band.

Result: ``seeds``, ``iterations``, ``rmse_manual_deg`` (4, median), ``rmse_manual_deg_iqr``,
``rmse_optimized_deg_median`` (4), ``rmse_optimized_deg_iqr`` (4 ``[q25, q75]`` pairs),
``seeds_merged`` (finished seeds already in ``DIR`` that this invocation did not name),
``tenfold_within_60`` (4: seeds per DoF), ``tenfold_iteration`` and ``p0_band`` (per seed, per
DoF), ``run_dirs``, ``seeds_run`` / ``seeds_skipped`` (this invocation), ``files``, ``time_s``.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.control.params import ControlConfig, load_control_config
from pamarm.experiments import paper
from pamarm.experiments.common import (
    SEED_RANGE,
    add_backend_options,
    add_config_options,
    add_number,
    add_out_option,
    check_backend_options,
    prepare_out,
)
from pamarm.experiments.tuning import ITERATIONS_OPTION, run_config, run_tuning
from pamarm.learning.store import DB_NAME, RESULT_NAME, TrialStore
from pamarm.learning.study import TENFOLD_WITHIN, iqr, median, tenfold_iterations, tenfold_within, trace_band
from pamarm.learning.tuning import min_trace
from pamarm.parallel import parallel_map
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.interface import N_DOF

MAX_SEEDS = 1000
"""Most seeds one study accepts (each is a full Algorithm 1 run; 1000 at 200 iterations: days of CPU)."""
_SEED_DIR = re.compile(r"seed_([0-9]+)")


# --------------------------------------------------------------------------- seeds


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-9"``, ``"0,3,5"`` or ``"0-2,7"`` (inclusive ranges), in the order given.

    Raises ``ValueError`` for an empty item, anything but ASCII digits (a full-width or superscript
    digit is not a seed), a descending range, a seed outside
    :data:`~pamarm.experiments.common.SEED_RANGE`, more than :data:`MAX_SEEDS` seeds in all (checked
    before any list is built) or a seed listed twice.
    """
    lo, hi = SEED_RANGE
    seeds: list[int] = []
    for item in text.split(","):
        ends = [e.strip() for e in item.strip().split("-")]
        if len(ends) > 2 or not all(re.fullmatch(r"[0-9]+", e) for e in ends):
            raise ValueError(f"--seeds: expected N or N-M (integers >= 0) separated by commas, got {item!r}")
        first, last = int(ends[0]), int(ends[-1])
        if last < first:
            raise ValueError(f"--seeds: the range {item.strip()!r} runs backwards; write {last}-{first}")
        if last > hi:
            raise ValueError(f"--seeds: allowed range [{lo}, {hi}], got {last}")
        if len(seeds) + last - first + 1 > MAX_SEEDS:
            raise ValueError(
                f"--seeds: at most {MAX_SEEDS} seeds per study, got {len(seeds) + last - first + 1} or more "
                f"in {text!r}"
            )
        seeds.extend(range(first, last + 1))
    repeated = sorted({s for s in seeds if seeds.count(s) > 1})
    if repeated:
        raise ValueError(f"--seeds: seed(s) {repeated} listed more than once in {text!r}")
    return seeds


def _seeds_option(text: str) -> list[int]:
    try:
        return parse_seeds(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix("--seeds: ")) from None


def seed_dir(out: Path, seed: int) -> Path:
    """The run directory of ``seed`` in the study folder ``out``."""
    return out / f"seed_{seed}"


def stored_seeds(out: Path) -> list[int]:
    """The seeds with a run directory (``seed_<s>`` holding a trial store) in the study folder ``out``."""
    if not out.is_dir():
        return []
    found = (_SEED_DIR.fullmatch(d.name) for d in out.iterdir() if (d / DB_NAME).is_file())
    return sorted(int(m.group(1)) for m in found if m is not None)


# --------------------------------------------------------------------------- running the seeds


@dataclass(frozen=True)
class SeedRun:
    """One seed's Algorithm 1 run (picklable: it travels to a worker process or a Ray task)."""

    run_dir: Path
    seed: int
    iterations: int
    control: ControlConfig
    arm: ArmConfig

    def __call__(self) -> dict[str, Any]:
        """Run or resume the seed (one torch thread); its result dict."""
        import torch

        torch.set_num_threads(1)
        resume = self.run_dir if (self.run_dir / DB_NAME).exists() else None
        out = None if resume is not None else self.run_dir
        return run_tuning(
            out, self.iterations, self.seed, resume, control=self.control, arm=self.arm, progress=False
        )


def _call(run: SeedRun) -> dict[str, Any]:
    return run()


def finished(run: SeedRun) -> bool:
    """True if ``run`` has its result; its stored configuration is checked against ``run``'s first.

    Raises :class:`~pamarm.learning.store.StoreError` when the stored run is another one.
    """
    if not (run.run_dir / DB_NAME).exists():
        return False
    with TrialStore.open(run.run_dir, read_only=True) as store:
        store.check_compatible(run_config(run.control, run.arm, run.iterations, run.seed))
    return (run.run_dir / RESULT_NAME).is_file()


def run_seeds(runs: Sequence[SeedRun], backend: str, workers: int, ray_address: str | None) -> None:
    """Run every seed of ``runs``: in this process (one process worker), on a spawned pool, or on Ray."""
    parallel_map(_call, runs, workers, backend, ray_address=ray_address)


# --------------------------------------------------------------------------- aggregation


@dataclass(frozen=True)
class SeedOutcome:
    """What the study reads back from one seed's run directory."""

    seed: int
    run_dir: Path
    rmse_manual_deg: np.ndarray
    rmse_optimized_deg: np.ndarray
    min_trace: np.ndarray
    p0_band: list[list[float] | None]


def load_outcome(run: SeedRun) -> SeedOutcome:
    """The finished seed ``run``'s RMSEs (4,), ``p0`` bands and minimum-objective trace (4, N_it)."""
    result = json.loads((run.run_dir / RESULT_NAME).read_text())
    with TrialStore.open(run.run_dir, read_only=True) as store:
        trials = store.trials()
    traces = np.stack([min_trace([t for t in trials if t.dof == d], run.iterations) for d in range(N_DOF)])
    return SeedOutcome(
        seed=run.seed,
        run_dir=run.run_dir,
        rmse_manual_deg=np.asarray(result["rmse_manual_deg"], dtype=float),
        rmse_optimized_deg=np.asarray(result["rmse_optimized_deg"], dtype=float),
        min_trace=traces,
        p0_band=result["p0_band"],
    )


def _cell(mid: float, band: np.ndarray) -> str:
    return f"{mid:.2f} [{band[0]:.2f}, {band[1]:.2f}]"


def write_study_table(outcomes: Sequence[SeedOutcome], counts: np.ndarray, out_dir: Path) -> Path:
    """Write ``out_dir/study.md``: ``tab:perfcomp`` over seeds, tenfold counts, ``p0`` bands per seed."""
    manual = np.stack([o.rmse_manual_deg for o in outcomes])
    optimized = np.stack([o.rmse_optimized_deg for o in outcomes])
    m_mid, m_iqr, o_mid, o_iqr = median(manual), iqr(manual), median(optimized), iqr(optimized)
    n, iterations = len(outcomes), outcomes[0].min_trace.shape[1]
    lines = [
        f"# Study: Algorithm 1 over {n} seeds ({', '.join(str(o.seed) for o in outcomes)}), "
        f"{iterations} iterations per DoF",
        "",
        "tab:perfcomp over seeds: RMSE (deg), median [interquartile range].",
        "",
        "| DoF | RMSE manual | RMSE optimized | paper manual | paper optimized | "
        f"seeds with 10x drop within {TENFOLD_WITHIN} it. |",
        "|---|---|---|---|---|---|",
    ]
    for dof, label in enumerate(DOF_LABELS):
        lines.append(
            f"| {label} | {_cell(m_mid[dof], m_iqr[dof])} | {_cell(o_mid[dof], o_iqr[dof])} | "
            f"{paper.RMSE_MANUAL_DEG[dof]:.2f} | {paper.RMSE_OPTIMIZED_DEG[dof]:.2f} | {counts[dof]} of {n} |"
        )
    lines += ["", "p0 band near the Pareto front (fig:pareto) per seed:", ""]
    lines += ["| seed | " + " | ".join(DOF_LABELS) + " |", "|---" * (N_DOF + 1) + "|"]
    for o in outcomes:
        bands = ["-" if b is None else f"[{b[0]:.2f}, {b[1]:.2f}]" for b in o.p0_band]
        lines.append(f"| {o.seed} | " + " | ".join(bands) + " |")
    paper_bands = " | ".join(f"[{lo:.2f}, {hi:.2f}]" for lo, hi in paper.P0_BAND)
    lines.append(f"| paper | {paper_bands} |")
    path = out_dir / "study.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def plot_mintrace_band(min_traces: np.ndarray, out_dir: Path, name: str = "mintrace") -> Path:
    """``fig:mintrace`` over seeds: per DoF the median of the (S, 4, N) traces and their IQR band, log y."""
    mid, low, high = trace_band(min_traces)
    fig, ax = new_figure(width=7.0, height=4.3)
    iterations = np.arange(1, mid.shape[1] + 1)
    for dof in range(N_DOF):
        (line,) = ax.plot(iterations, mid[dof], label=DOF_LABELS[dof])
        ax.fill_between(iterations, low[dof], high[dof], color=line.get_color(), alpha=0.25, lw=0)
    if mid.shape[1] >= TENFOLD_WITHIN:
        ax.axvline(TENFOLD_WITHIN, color="0.5", ls=":", lw=1.0)  # where the tenfold drop is counted
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("minimum objective so far")
    ax.set_title(f"Minimum objective over {min_traces.shape[0]} seeds: median and interquartile band")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return save(fig, out_dir, name)


def summarize_study(outcomes: Sequence[SeedOutcome], out_dir: Path) -> dict[str, Any]:
    """The study's statistics (module docstring) and its files, written into ``out_dir``."""
    manual = np.stack([o.rmse_manual_deg for o in outcomes])
    optimized = np.stack([o.rmse_optimized_deg for o in outcomes])
    traces = np.stack([o.min_trace for o in outcomes])
    counts = tenfold_within(traces)
    files = {
        "study": write_study_table(outcomes, counts, out_dir),
        "mintrace": plot_mintrace_band(traces, out_dir),
    }
    return {
        "seeds": [o.seed for o in outcomes],
        "iterations": int(traces.shape[2]),
        "rmse_manual_deg": median(manual),
        "rmse_manual_deg_iqr": iqr(manual),
        "rmse_optimized_deg_median": median(optimized),
        "rmse_optimized_deg_iqr": iqr(optimized),
        "rmse_paper_deg": {
            "manual": list(paper.RMSE_MANUAL_DEG),
            "optimized": list(paper.RMSE_OPTIMIZED_DEG),
        },
        f"tenfold_within_{TENFOLD_WITHIN}": counts,
        "tenfold_iteration": tenfold_iterations(traces),
        "p0_band": [o.p0_band for o in outcomes],
        "run_dirs": [str(o.run_dir) for o in outcomes],
        "files": {name: str(path) for name, path in files.items()},
    }


def run_study(
    out: Path,
    seeds: Sequence[int],
    iterations: int | None = None,
    *,
    backend: str = "process",
    workers: int = 1,
    ray_address: str | None = None,
    control: ControlConfig | None = None,
    arm: ArmConfig | None = None,
) -> dict[str, Any]:
    """Run (or resume) Algorithm 1 for every seed in ``out/seed_<s>`` and aggregate (module docstring).

    Args:
        out: the study folder (claimed by the caller, e.g. with ``prepare_out``).
        seeds: run seeds, distinct.
        iterations: ``N_it`` per DoF of every seed (default ``control.tuning.iterations``).
        backend: ``"process"`` (``workers`` spawned processes; 1 runs here) or ``"ray"``.
        workers: seeds run at once (Ray: the CPUs of the local instance it starts).
        ray_address: a Ray cluster's address; None starts a local instance.
        control, arm: configurations (default: the packaged ones).
    """
    start = time.perf_counter()
    control = load_control_config() if control is None else control
    arm = load_arm_config() if arm is None else arm
    iterations = control.tuning.iterations if iterations is None else iterations
    runs = [SeedRun(seed_dir(out, s), s, iterations, control, arm) for s in seeds]
    todo = [r for r in runs if not finished(r)]
    others = [
        SeedRun(seed_dir(out, s), s, iterations, control, arm) for s in stored_seeds(out) if s not in seeds
    ]
    merged = [r for r in others if finished(r)]  # finished() refuses a stored seed of another configuration
    for run in todo:
        prepare_out(run.run_dir, "tune")
    run_seeds(todo, backend, workers, ray_address)
    summary = summarize_study([load_outcome(r) for r in sorted(runs + merged, key=lambda r: r.seed)], out)
    ran = [r.seed for r in todo]
    return {
        **summary,
        "seeds_run": ran,
        "seeds_skipped": [s for s in seeds if s not in ran],
        "seeds_merged": [r.seed for r in merged],
        "time_s": time.perf_counter() - start,
    }


# --------------------------------------------------------------------------- command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--seeds",
        type=_seeds_option,
        required=True,
        metavar="SEEDS",
        help=f'run seeds: ranges and lists such as "0-9", "0,3,5" or "0-2,7" (at most {MAX_SEEDS} seeds, '
        f"each in [{SEED_RANGE[0]}, {SEED_RANGE[1]}]); the table covers every finished seed in --out",
    )
    add_number(
        parser,
        "--iterations",
        ITERATIONS_OPTION,
        None,
        f"iterations per DoF, N_it (default [tuning] iterations = {ControlConfig().tuning.iterations})",
    )
    add_backend_options(parser, workers=1)
    add_out_option(parser, "results/study")
    add_config_options(parser, control=True)


def run(args: argparse.Namespace) -> dict[str, Any]:
    check_backend_options(args)
    out = prepare_out(args.out, args.command, args.force)
    return run_study(
        out,
        args.seeds,
        args.iterations,
        backend=args.backend,
        workers=args.workers,
        ray_address=args.ray_address,
        control=load_control_config(args.control_config),
        arm=load_arm_config(args.arm_config),
    )
