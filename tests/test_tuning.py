"""Algorithm 1 (alg:bo): order, parameters, seeds, failed trials, resume (also after SIGKILL), reweight."""

import dataclasses
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from toy_robot import ScriptedArm, ToyArm

import pamarm.learning.tuning as tuning
from pamarm.control.params import load_control_config
from pamarm.control.trace import Status
from pamarm.control.trajectories import sine
from pamarm.experiments.reweight import reweight
from pamarm.experiments.tuning import make_problem, run_config, run_tuning, sim_factory
from pamarm.learning.analysis import tenfold_iteration
from pamarm.learning.bo import BayesianOptimizer
from pamarm.learning.losses import Losses, rmse_deg
from pamarm.learning.seeding import derived_seed
from pamarm.learning.store import DB_NAME, LOCK_NAME, StoreError, Trial, TrialStore
from pamarm.learning.tuning import (
    TuningProblem,
    check_weights,
    min_trace,
    reweighted,
    rollout_theta,
    summarize,
    tune,
)
from pamarm.robot.arm_config import load_arm_config

REPO = Path(__file__).resolve().parents[1]
CONTROL = load_control_config()
SHORT = sine(1.0, np.deg2rad([20.0, 30.0, 40.0, 30.0]), np.zeros(4), 1.0, ToyArm().dt)
"""A 1 s reference, so that the toy-robot tests run in seconds (the SIGKILL test uses the real one)."""
CHEAP_BO = {"raw_samples": 32, "local_samples": 16, "num_restarts": 1, "acq_maxiter": 10}


def toy_problem(iterations: int = 2, seed: int = 3, **kwargs) -> TuningProblem:
    lower, upper = CONTROL.bounds.arrays()
    w = CONTROL.weights
    return TuningProblem(
        reference=SHORT,
        theta_manual=CONTROL.manual.array(),
        lower=lower,
        upper=upper,
        weights=(w.w_pos, w.w_vel, w.w_act),
        iterations=iterations,
        seed=seed,
        **kwargs,
    )


def toy_factory() -> ToyArm:
    return ToyArm()


def outcomes_equal(a: list[Trial] | tuple[Trial, ...], b: list[Trial] | tuple[Trial, ...]) -> bool:
    return len(a) == len(b) and all(x.same_outcome(y) for x, y in zip(a, b, strict=True))


def test_algorithm_1_runs_the_dofs_in_turn_with_manual_then_optimized_parameters(monkeypatch) -> None:
    used: list[np.ndarray] = []
    real_rollout = tuning.rollout

    def spy(robot, controller, reference, **kwargs):
        used.append(controller.theta.copy())
        return real_rollout(robot, controller, reference, **kwargs)

    monkeypatch.setattr(tuning, "rollout", spy)
    problem = toy_problem(iterations=3)
    result = tune(toy_factory, problem)

    assert [(t.dof, t.iteration) for t in result.trials] == [(d, k) for d in range(4) for k in range(3)]
    for trial, theta in zip(result.trials, used, strict=True):
        d = trial.dof
        np.testing.assert_array_equal(theta[d], trial.theta)
        np.testing.assert_array_equal(theta[:d], result.theta_opt[:d])  # already tuned: θ_opt
        np.testing.assert_array_equal(theta[d + 1 :], problem.theta_manual[d + 1 :])  # not yet: θ_man
        assert np.all(trial.theta >= problem.lower[d]) and np.all(trial.theta <= problem.upper[d])
        assert trial.robot_seed == derived_seed(3, tuning.TRIAL_STREAM, d, trial.iteration)
        w_pos, w_vel, w_act = problem.weights
        assert trial.loss == pytest.approx(
            w_pos * trial.losses.pos[d] + w_vel * trial.losses.vel[d] + w_act * trial.losses.act[d]
        )
    for d in range(4):
        own = [t for t in result.trials if t.dof == d]
        best = min(own, key=lambda t: t.loss)
        np.testing.assert_array_equal(result.theta_opt[d], best.theta)
        assert result.best_loss[d] == best.loss and result.best_iteration[d] == best.iteration
        assert result.best_losses.pos[d] == best.losses.pos[d]
        np.testing.assert_array_equal(result.min_trace[d], np.minimum.accumulate([t.loss for t in own]))
    # The first θ_i of each DoF is the optimizer's first (uniform random) design point.
    for d in range(4):
        np.testing.assert_array_equal(result.trials[3 * d].theta, problem.optimizer(d).ask())


def test_same_seed_gives_identical_trials_and_another_seed_does_not() -> None:
    a, b = tune(toy_factory, toy_problem(seed=5)), tune(toy_factory, toy_problem(seed=5))
    assert outcomes_equal(a.trials, b.trials)
    c = tune(toy_factory, toy_problem(seed=6))
    assert not np.array_equal(a.trials[0].theta, c.trials[0].theta)


class CrashError(RuntimeError):
    pass


class CrashingArm(ToyArm):
    """A toy arm whose reset raises before rollout number ``after`` (0-based) starts."""

    def __init__(self, after: int) -> None:
        self.after, self.rollouts = after, 0
        super().__init__()

    def reset(self, seed=None, q0=None):
        if seed is not None:  # a rollout's reset (construction resets without a seed)
            if self.rollouts == self.after:
                raise CrashError(f"crash before trial {self.after}")
            self.rollouts += 1
        return super().reset(seed=seed, q0=q0)


def crashing_factory(after: int):
    return lambda: CrashingArm(after)


def test_an_interrupted_run_resumes_to_the_uninterrupted_result(tmp_path: Path) -> None:
    """With n_initial < iterations the GP is fitted, so the rebuilt optimizers are exercised too."""
    problem = toy_problem(iterations=3, seed=9, optimizer_options={"n_initial": 2, **CHEAP_BO})
    with TrialStore.create(tmp_path / "whole", {}, seed=9) as store:
        reference = tune(toy_factory, problem, store)
    # k = 5: DoF2 in its design, its next ask a GP ask on a rebuilt optimizer; k = 12: everything done.
    with TrialStore.create(tmp_path / "crashed", {}, seed=9) as store, pytest.raises(CrashError):
        tune(crashing_factory(5), problem, store)
    for run, k in (("crashed", 5), ("whole", 12)):
        with TrialStore.open(tmp_path / run) as store:
            kept = store.trials()
            assert len(kept) == k
            resumed = tune(toy_factory, problem, store)
        assert resumed.resumed == k
        assert outcomes_equal(resumed.trials, reference.trials)
        kept_times = [t.wall_s for t in kept]
        assert kept_times == [t.wall_s for t in resumed.trials[:k]]  # kept, not rerun
        np.testing.assert_array_equal(resumed.theta_opt, reference.theta_opt)
        np.testing.assert_array_equal(resumed.min_trace, reference.min_trace)


def test_resume_refuses_stored_trials_that_are_not_a_prefix(tmp_path: Path) -> None:
    problem = toy_problem(iterations=2)
    trial = tuning.run_trial(ToyArm(), problem, problem.theta_manual, dof=1, iteration=0)
    with TrialStore.create(tmp_path, {}, seed=3) as store:
        store.add(trial)
        with pytest.raises(StoreError, match=r"stored trial #0 is \(DoF2, iteration 0\), expected \(DoF1"):
            tune(toy_factory, problem, store)


def test_aborted_trials_are_stored_and_told_as_failed(tmp_path: Path, monkeypatch) -> None:
    told: list[tuple[float | None, bool]] = []
    real_tell = BayesianOptimizer.tell

    def spy(self, x, y, failed=False):
        told.append((y, failed))
        real_tell(self, x, y, failed=failed)

    monkeypatch.setattr(BayesianOptimizer, "tell", spy)

    class EveryOtherBeyond(ToyArm):
        """Every other rollout (the first included) reads 84 deg: past the safety margin."""

        def __init__(self) -> None:
            self.rollouts = 0
            super().__init__()

        def reset(self, seed=None, q0=None):
            self.rollouts += seed is not None
            return super().reset(seed=seed, q0=q0)

        def _observe(self, p_des, clipped=None):
            obs = super()._observe(p_des, clipped)
            if self.rollouts % 2:
                return dataclasses.replace(obs, q=np.full(4, np.deg2rad(84.0)))
            return obs

    beyond = ScriptedArm(lambda t: (np.full(4, np.deg2rad(84.0)), np.zeros(4)))
    problem = toy_problem(iterations=2)
    with TrialStore.create(tmp_path, {}, seed=3) as store:
        result = tune(EveryOtherBeyond, problem, store)
        stored = store.trials()
    assert [t.failed for t in stored] == [True, False] * 4
    assert [f for _, f in told] == [True, False] * 4 and all(y is None for y, f in told if f)
    failed = stored[0]
    assert failed.status is Status.ABORTED and "beyond the safety margin" in failed.reason
    assert np.isnan(failed.losses.pos).all()  # aborted at its first observation: no sample
    for d in range(4):
        np.testing.assert_array_equal(result.theta_opt[d], stored[2 * d + 1].theta)
    assert np.isnan(result.min_trace[:, 0]).all() and np.isfinite(result.min_trace[:, 1]).all()

    everything_fails = tune(lambda: beyond, problem)
    np.testing.assert_array_equal(everything_fails.theta_opt, problem.theta_manual)  # θ_man kept
    assert np.isnan(everything_fails.best_loss).all() and (everything_fails.best_iteration == -1).all()


@pytest.mark.parametrize(
    ("weights", "message"),
    [
        ((-1.0, 0.0, 0.0), r"w_pos must be a finite weight in \[0, inf\), got -1.0"),
        ((1.0, float("nan"), 0.0), "w_vel must be a finite weight"),
        ((1.0, 0.0, float("inf")), "w_act must be a finite weight"),
        ((0.0, 0.0, 0.0), "must not all be zero"),
    ],
)
def test_weights_are_validated(weights, message) -> None:
    with pytest.raises(ValueError, match=message):
        check_weights(*weights)


def test_problem_is_validated() -> None:
    with pytest.raises(ValueError, match="iterations must be an integer >= 1, got 0"):
        toy_problem(iterations=0)
    lower, upper = CONTROL.bounds.arrays()
    upper[2, 5] = lower[2, 5]
    with pytest.raises(ValueError, match=r"DoF3 kacc: \[0.0, 0.0\]"):
        dataclasses.replace(toy_problem(), upper=upper)
    with pytest.raises(ValueError, match="include must list DoF indices"):
        toy_problem(include=(4,))


def hand_trial(dof: int, iteration: int, pos: float, vel: float, failed: bool = False) -> Trial:
    per_dof = Losses(pos=np.full(4, pos), vel=np.full(4, vel), act=np.zeros(4))
    return Trial(
        dof=dof,
        iteration=iteration,
        theta=np.full(7, 0.1 * iteration),
        losses=per_dof,
        loss=None if failed else pos + 0.01 * vel,
        status=Status.ABORTED if failed else Status.OK,
        reason="aborted" if failed else "",
        robot_seed=0,
        wall_s=0.0,
        ask_s=0.0,
    )


def test_reweighting_recomputes_losses_from_the_components() -> None:
    # Stored weights (1, 0.01, 0.01): losses 2.0, 1.51 and a failed trial -> iteration 1 is best.
    trials = [
        hand_trial(0, 0, 1.0, 100.0),
        hand_trial(0, 1, 1.5, 1.0),
        hand_trial(0, 2, 0.1, 0.1, failed=True),
    ]
    manual = CONTROL.manual.array()
    stored = summarize(trials, manual, 3)
    assert stored.best_iteration[0] == 1 and stored.best_loss[0] == 1.51
    same = summarize(reweighted(trials, (1.0, 0.01, 0.01), None), manual, 3)
    assert [t.loss for t in same.trials] == [t.loss for t in trials]
    by_position = summarize(reweighted(trials, (1.0, 0.0, 0.0), None), manual, 3)
    assert by_position.best_iteration[0] == 0 and by_position.best_loss[0] == 1.0
    assert by_position.trials[2].failed  # failed trials stay failed


def test_min_trace_and_tenfold_iteration() -> None:
    trials = [hand_trial(0, 0, 5.0, 0.0, failed=True), hand_trial(0, 1, 4.0, 0.0), hand_trial(0, 2, 8.0, 0.0)]
    trials.append(hand_trial(0, 3, 0.3, 0.0))
    trace = min_trace(trials, 5)
    np.testing.assert_array_equal(trace[:4], [np.nan, 4.0, 4.0, 0.3])
    assert np.isnan(trace[4])  # not run yet
    assert tenfold_iteration(trace) == 3
    assert tenfold_iteration(np.array([4.0, 3.0, 0.5])) is None
    assert tenfold_iteration(np.full(3, np.nan)) is None


def test_reweight_command_reports_the_best_trials_under_new_weights(tmp_path: Path) -> None:
    from pamarm.config import to_dict

    weights = {"w_pos": 1.0, "w_vel": 0.01, "w_act": 0.01}  # the stored weights hand_trial scores with
    config = {"control": {"weights": weights, "manual": to_dict(CONTROL.manual)}}
    config |= {"iterations": 2, "include": None}
    with TrialStore.create(tmp_path, config, seed=0) as store:
        for d in range(4):
            store.add(hand_trial(d, 0, 1.0, 100.0))
            store.add(hand_trial(d, 1, 1.5, 1.0, failed=d == 3))
    out = reweight(tmp_path)
    assert out["best_iteration"] == [1, 1, 1, 0] and out["best_changed"] == [False] * 4
    out = reweight(tmp_path, w_vel=0.0)
    assert out["best_iteration"] == [0, 0, 0, 0]
    assert out["best_changed"] == [True, True, True, False]
    assert out["best_loss"] == [1.0] * 4 and out["weights"] == {"w_pos": 1.0, "w_vel": 0.0, "w_act": 0.01}
    assert (
        out["best_theta"][0] == [0.0] * 7 and out["n_trials"] == [2] * 4 and out["n_failed"] == [0, 0, 0, 1]
    )
    with pytest.raises(ValueError, match="w_act must be a finite weight"):
        reweight(tmp_path, w_act=-0.5)
    (tmp_path / "elsewhere").mkdir()
    with pytest.raises(StoreError, match="not a tuning run"):
        reweight(tmp_path / "elsewhere")


def test_tune_command_refuses_to_overwrite_or_resume_what_it_should_not(tmp_path: Path) -> None:
    TrialStore.create(tmp_path / "run", run_config(CONTROL, load_arm_config(), 3, 0), seed=0).close()
    before = (tmp_path / "run" / DB_NAME).read_bytes()
    with pytest.raises(StoreError, match="already holds a run"):
        run_tuning(tmp_path / "run", iterations=3, progress=False)
    with pytest.raises(StoreError, match="not a tuning run"):
        run_tuning(resume=tmp_path, progress=False)
    with pytest.raises(
        StoreError, match=r"differs from the stored run in 1 key\(s\): iterations: stored 3, req"
    ):
        run_tuning(resume=tmp_path / "run", iterations=4, progress=False)
    with pytest.raises(
        StoreError, match=r"in 1 key\(s\): arm.physics.joint_limit_deg: stored 85.0, requested 80"
    ):
        arm = load_arm_config()
        physics = dataclasses.replace(arm.physics, joint_limit_deg=80.0)
        run_tuning(resume=tmp_path / "run", arm=dataclasses.replace(arm, physics=physics), progress=False)
    assert (tmp_path / "run" / DB_NAME).read_bytes() == before
    assert {p.name for p in (tmp_path / "run").iterdir()} == {DB_NAME, LOCK_NAME}


def count_trials(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"{db.as_uri()}?mode=ro", uri=True) as con:
            return int(con.execute("SELECT COUNT(*) FROM trials").fetchone()[0])
    except sqlite3.OperationalError:  # locked while the run commits
        return 0


def kill_after(proc: subprocess.Popen, db: Path, k: int, report: dict) -> None:
    """Poll ``db`` until it holds >= ``k`` trials, then SIGKILL ``proc``; say in ``report`` what happened."""
    deadline = time.monotonic() + 120.0
    while count_trials(db) < k:
        if proc.poll() is not None or time.monotonic() > deadline:
            report["error"] = "the run ended before it was killed" if proc.poll() is not None else "timeout"
            return
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)


def test_sigkilled_run_loses_no_committed_trial_and_resumes_to_the_uninterrupted_run(tmp_path: Path) -> None:
    """`pamarm tune` on the simulated arm, SIGKILLed after >= 3 trials, resumed = an uninterrupted run."""
    killed = tmp_path / "killed"
    command = [sys.executable, "-m", "pamarm.cli", "tune", "--iterations", "3", "--seed", "11"]
    proc = subprocess.Popen(
        [*command, "--out", str(killed)], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    report: dict[str, str] = {}
    killer = threading.Thread(target=kill_after, args=(proc, killed / DB_NAME, 3, report))
    killer.start()
    try:  # meanwhile, the uninterrupted run (in memory) with the same seed
        arm = load_arm_config()
        problem = make_problem(CONTROL, arm, iterations=3, seed=11)
        reference = tune(sim_factory(arm), problem)
    finally:
        killer.join()
        proc.wait()
    assert not report, report
    assert proc.returncode == -signal.SIGKILL
    with TrialStore.open(killed) as store:
        kept = store.trials()
    assert 3 <= len(kept) < 12

    resumed = run_tuning(resume=killed, progress=False)
    with TrialStore.open(killed) as store:
        after = store.trials()
    assert len(after) == 12 and resumed["resumed_trials"] == len(kept)
    assert outcomes_equal(after[: len(kept)], kept)
    assert all(
        x.wall_s == y.wall_s for x, y in zip(kept, after, strict=False)
    )  # kept as they were, not rerun
    assert outcomes_equal(after, reference.trials)
    assert resumed["theta_opt"] == reference.theta_opt.tolist()
    assert resumed["best_loss"] == reference.best_loss.tolist()
    optimized = rollout_theta(sim_factory(arm)(), problem, reference.theta_opt, problem.evaluation_seed)
    assert resumed["rmse_optimized_deg"] == rmse_deg(optimized).tolist()
    for name in ("mintrace.png", "botrack.png", "pareto.png", "perfcomp.md", "trace_optimized.npz"):
        assert (killed / name).is_file()


WRITER = """
import sys, time
from pathlib import Path
from pamarm.learning.store import StoreError, TrialStore
run, go = Path(sys.argv[1]), Path(sys.argv[2])
try:
    store = TrialStore.open(run)
except StoreError as err:
    print("refused:", err, flush=True)
    sys.exit(3)
print("locked", flush=True)
sys.path.insert(0, {tests!r})
from test_tuning import toy_problem  # the tuning's imports (4 CPU-s) in the writer that holds the lock only
from toy_robot import ToyArm
from pamarm.learning.tuning import tune
deadline = time.monotonic() + 60.0
while not go.exists() and time.monotonic() < deadline:
    time.sleep(0.01)
with store:
    tune(ToyArm, toy_problem(iterations=2, seed=4), store)
print("done", flush=True)
"""


def test_two_writers_on_one_run_one_is_refused_and_the_store_equals_a_single_writer_run(
    tmp_path: Path,
) -> None:
    run, go = tmp_path / "run", tmp_path / "go"
    TrialStore.create(run, {}, seed=4).close()
    command = [sys.executable, "-c", WRITER.format(tests=str(REPO / "tests")), str(run), str(go)]
    first = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        assert first.stdout is not None and first.stdout.readline().strip() == "locked"
        second = subprocess.run(command, capture_output=True, text=True, timeout=120)
        assert second.returncode == 3, second.stderr
        assert f"in use by another writer (PID {first.pid}" in second.stdout
        go.touch()
        out, _ = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait(timeout=30)
    assert first.returncode == 0 and out.strip() == "done"
    with TrialStore.open(run, read_only=True) as store:
        stored = store.trials()
    assert outcomes_equal(stored, tune(toy_factory, toy_problem(iterations=2, seed=4)).trials)


def test_a_read_only_store_fails_on_resume_before_any_trial_is_simulated(tmp_path: Path, monkeypatch) -> None:
    TrialStore.create(tmp_path / "run", run_config(CONTROL, load_arm_config(), 3, 0), seed=0).close()
    db = tmp_path / "run" / DB_NAME
    db.chmod(0o444)
    simulated: list[int] = []
    monkeypatch.setattr(tuning, "rollout", lambda *args, **kwargs: simulated.append(1))
    try:
        with pytest.raises(StoreError, match="is read-only"):
            run_tuning(resume=tmp_path / "run", progress=False)
    finally:
        db.chmod(0o644)
    assert simulated == []
    assert {p.name for p in (tmp_path / "run").iterdir()} == {DB_NAME, LOCK_NAME}


def test_weights_that_overflow_every_loss_are_refused_cleanly() -> None:
    trials = [hand_trial(0, 0, 1.0, 100.0), hand_trial(0, 1, 1.5, 1.0)]
    with pytest.raises(ValueError, match=r"make the loss of trial \(DoF1, iteration 0\) overflow"):
        reweighted(trials, (1e308, 1e308, 0.0), None)
    assert [t.loss for t in reweighted(trials, (1e300, 0.0, 0.0), None)] == [1e300, 1.5e300]


def test_tune_builds_one_robot_and_seeds_every_trial_through_its_reset() -> None:
    built: list[ToyArm] = []

    def factory() -> ToyArm:
        built.append(ToyArm())
        return built[-1]

    problem = toy_problem(iterations=2, seed=8)
    result = tune(factory, problem)
    (arm,) = built
    expected = [problem.robot_seed(d, k) for d in range(4) for k in range(2)]
    assert arm.seeds == [None, *expected]  # construction, then one seeded reset per trial
    assert [t.robot_seed for t in result.trials] == expected
    assert expected == [derived_seed(8, tuning.TRIAL_STREAM, d, k) for d in range(4) for k in range(2)]
    assert len(set(expected)) == len(expected)


class GridOptimizer:
    """A minimal :class:`~pamarm.learning.bo.Optimizer`: the box's lower corner, then its center, ..."""

    def __init__(self, bounds: np.ndarray, seed: int) -> None:
        self.bounds, self.seed, self.told = bounds, seed, []

    def ask(self) -> np.ndarray:
        fraction = (len(self.told) % 3) / 2.0
        return self.bounds[:, 0] + fraction * (self.bounds[:, 1] - self.bounds[:, 0])

    def tell(self, x: np.ndarray, y: float | None, failed: bool = False) -> None:
        self.told.append((x, y, failed))


def test_the_optimizer_is_an_explicit_argument() -> None:
    made: list[GridOptimizer] = []

    def factory(bounds: np.ndarray, seed: int) -> GridOptimizer:
        made.append(GridOptimizer(bounds, seed))
        return made[-1]

    problem = toy_problem(iterations=3, seed=2, optimizer_factory=factory)
    result = tune(toy_factory, problem)
    assert [o.seed for o in made] == [derived_seed(2, tuning.OPTIMIZER_STREAM, d) for d in range(4)]
    for d, opt in enumerate(made):
        np.testing.assert_array_equal(opt.bounds, problem.bounds(d))
        assert len(opt.told) == 3
        own = [t for t in result.trials if t.dof == d]
        np.testing.assert_array_equal(own[0].theta, problem.lower[d])
        np.testing.assert_array_equal(own[2].theta, problem.upper[d])
        assert [y for _, y, _ in opt.told] == [t.loss for t in own]
