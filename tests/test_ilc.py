"""Iterative learning control: the law on linear plants with known rates, the Q-filter, the limits,
the store's resume, the configuration and the command."""

from __future__ import annotations

import json
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from toy_robot import ToyArm

from pamarm.cli import main
from pamarm.config import to_dict
from pamarm.control.ilc import (
    LearningLaw,
    Safeguard,
    advance,
    contraction,
    learn,
    lifted,
    q_filter,
    safeguard,
    toeplitz_lower,
)
from pamarm.control.params import ControlConfig, IlcConfig
from pamarm.control.trajectories import Reference
from pamarm.experiments.render import default_params, hit_motion, load_setup
from pamarm.learning.ilc import IlcProblem, IlcStore, learn_feedforward, rmse_matrix
from pamarm.learning.store import StoreError

DT = 0.01
N = 200


def _law(gain: float, lead: int, cutoff: float | None = None, penalty: float = 0.0) -> LearningLaw:
    return LearningLaw(
        gain=np.full(4, gain),
        derivative_gain=np.zeros(4),
        lead=np.full(4, lead),
        cutoff_hz=None if cutoff is None else np.full(4, cutoff),
        order=2,
        excess_penalty=penalty,
        dt=DT,
    )


def _trials(plant: np.ndarray, law: LearningLaw, r: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """ILC on the lifted linear plant ``y = P f`` (every DoF alike): errors (n, N), inputs (n+1, N)."""
    f = np.zeros((r.size, 4))
    errors, inputs = [], [f[:, 0].copy()]
    zero = np.zeros_like(f)
    for _ in range(n):
        e = r[:, None] - plant @ f
        errors.append(e[:, 0].copy())
        f = learn(law, f, e, zero, f, zero)
        inputs.append(f[:, 0].copy())
    return np.array(errors), np.array(inputs)


def test_delay_plant_error_shrinks_by_exactly_one_minus_gain_times_plant_gain_per_trial() -> None:
    """``y[k] = b f[k-1]`` with lead 1 and gain γ: ``e_{j+1}[k] = (1 - γ b) e_j[k]`` for ``k >= 1``."""
    b, gamma = 0.8, 0.5
    plant = toeplitz_lower(np.r_[0.0, b, np.zeros(N - 2)])
    r = 0.01 * np.sin(np.linspace(0.0, 3.0, N))
    errors, _ = _trials(plant, _law(gamma, 1), r, 12)
    for j in range(12):
        np.testing.assert_allclose(
            errors[j, 1:], (1 - gamma * b) ** j * errors[0, 1:], rtol=1e-12, atol=1e-15
        )
    np.testing.assert_array_equal(errors[:, 0], errors[0, 0])  # tick 0 is beyond any input's reach


def test_safeguard_turns_a_growing_gain_into_the_closed_form_contraction_of_the_halved_one() -> None:
    """Delay plant ``y[k] = b f[k-1]``, lead 1, ``γ b = 2.5``: plain ILC grows by ``|1 - γ b| = 1.5`` per
    trial. The safeguard (tolerance 0.1, factor 0.5) sees trial 1 above 1.1 × trial 0, returns to
    ``f_0`` with rate 0.5, and from then on the error shrinks by exactly ``|1 - 0.5 γ b| = 0.25``."""
    b, gamma = 0.8, 2.5 / 0.8
    plant = toeplitz_lower(np.r_[0.0, b, np.zeros(N - 2)])
    r = 0.01 * np.sin(np.linspace(0.0, 3.0, N))
    law = _law(gamma, 1)
    zero = np.zeros((N, 4))
    f, state, rmse = zero.copy(), Safeguard.start(N), []
    for _ in range(8):
        e = r[:, None] - plant @ f
        rmse.append(np.sqrt(np.mean(e[1:, 0] ** 2)))
        state, back = safeguard(state, f, np.sqrt(np.mean(e[1:] ** 2, axis=0)), 0.1, 0.5)
        f = np.where(back, state.best_f, learn(law, f, e, zero, f, zero, scale=state.scale))
    rmse = np.array(rmse)
    np.testing.assert_allclose(rmse[1] / rmse[0], 1.5, rtol=1e-12)  # the unguarded step grows
    np.testing.assert_allclose(rmse[2], rmse[0], rtol=1e-12)  # backtracked to f_0 ...
    np.testing.assert_allclose(rmse[3:] / rmse[2:-1], 0.25, rtol=1e-9)  # ... then the halved rate
    np.testing.assert_array_equal(state.scale, np.full(4, 0.5))
    _, plain = _trials(plant, law, r, 8)
    assert np.abs(plain[-1]).max() > 10 * np.abs(f).max()  # unguarded, the input keeps growing


def test_first_order_plant_contracts_at_the_closed_form_rate() -> None:
    """``y[k+1] = a y[k] + b f[k]``, lead 1, gain γ.

    Lifted with the relative degree taken out (outputs 1..N-1 against inputs 0..N-2), ``I - L P`` is
    Toeplitz with symbol ``1 - γ b / (1 - a e^{-iω})``: its 2-norm tends to the symbol's largest
    modulus, ``1 - γ b / (1 + a)`` at Nyquist; the last input reaches no output and is left out.
    """
    a, b, gamma = 0.5, 0.5, 0.5
    plant = toeplitz_lower(np.r_[0.0, b * a ** np.arange(N - 1)])
    shifted = plant[1:, :-1]
    omega = np.linspace(0.0, np.pi, 4001)
    closed_form = np.abs(1.0 - gamma * b / (1.0 - a * np.exp(-1j * omega))).max()
    assert closed_form == pytest.approx(1.0 - gamma * b / (1.0 + a))
    rate = contraction(shifted, gamma * np.eye(N - 1))
    assert rate == pytest.approx(closed_form, rel=0.01)
    assert rate <= closed_form + 1e-12
    # the trials' inputs approach the fixed point at least that fast, trial after trial
    r = 0.01 * np.sin(np.linspace(0.0, 6.0, N)) ** 2
    _, inputs = _trials(plant, _law(gamma, 1), r, 80)
    distance = np.linalg.norm(inputs[:-1, :-1] - inputs[-1, :-1], axis=1)[:40]
    assert (distance[1:] <= rate * distance[:-1] * (1 + 1e-9)).all()


def test_q_filter_stops_the_growth_of_a_mismatched_lead() -> None:
    """Plant delay 3 ticks, lead 1: ``‖I - L P‖₂ > 1`` and plain ILC grows; the Q-filter makes it contract."""
    plant = toeplitz_lower(np.r_[0.0, 0.0, 0.0, 0.6, np.zeros(N - 4)])
    r = 0.01 * np.sin(np.linspace(0.0, 2 * np.pi, N)) + 0.002 * np.random.default_rng(0).standard_normal(N)

    def lifted_law(cutoff: float | None) -> tuple[np.ndarray, np.ndarray | None]:
        learning = lifted(lambda x: 0.8 * advance(np.tile(x[:, None], (1, 4)), np.ones(4))[:, 0], N)
        if cutoff is None:
            return learning, None
        return learning, lifted(
            lambda x: q_filter(np.tile(x[:, None], (1, 4)), np.full(4, cutoff), 2, DT)[:, 0], N
        )

    plain = contraction(plant, *lifted_law(None))
    filtered = contraction(plant, *lifted_law(2.0))
    assert plain > 1.0 > filtered
    assert np.linalg.norm(lifted_law(2.0)[1], 2) <= 1.0 + 1e-12  # the Q-filter never amplifies
    plain_errors, _ = _trials(plant, _law(0.8, 1), r, 150)
    filtered_errors, _ = _trials(plant, _law(0.8, 1, cutoff=2.0), r, 150)
    rms = lambda e: np.sqrt(np.mean(e**2, axis=1))  # noqa: E731
    assert rms(plain_errors)[-1] > 10 * rms(plain_errors)[0]
    assert rms(filtered_errors)[-50:].max() <= 1.05 * rms(filtered_errors)[100]
    assert rms(filtered_errors)[-1] < rms(filtered_errors)[0]


def test_q_filter_has_zero_phase() -> None:
    t = np.arange(N) * DT
    x = np.tile(np.sin(2 * np.pi * 1.0 * t)[:, None], (1, 4))
    y = q_filter(x, np.full(4, 10.0), 2, DT)
    mid = slice(50, 150)
    np.testing.assert_allclose(y[mid], x[mid], atol=2e-3)  # 1 Hz passes at 10 Hz cutoff, no lag
    high = np.tile(np.sin(2 * np.pi * 30.0 * t)[:, None], (1, 4))
    assert np.abs(q_filter(high, np.full(4, 5.0), 2, DT)[mid]).max() < 0.01


def test_learned_feedforward_respects_the_command_limits_and_unlearns_the_excess() -> None:
    n = 50
    u_ff = np.full((n, 4), 0.9)
    e = np.full((n, 4), 1.0)  # a large error asks for much more feedforward
    f = learn(_law(5.0, 0), np.zeros((n, 4)), e, np.zeros((n, 4)), np.zeros((n, 4)), u_ff)
    np.testing.assert_allclose(u_ff + f, 1.0)  # clipped so that the controller's feedforward plus f is 1
    f0 = np.full((n, 4), 0.05)
    u_raw = np.full((n, 4), 1.5)  # the trial's command was beyond the limit by 0.5
    without = learn(_law(0.0, 0), f0, np.zeros((n, 4)), np.zeros((n, 4)), u_raw, np.zeros((n, 4)))
    with_penalty = learn(
        _law(0.0, 0, penalty=0.1), f0, np.zeros((n, 4)), np.zeros((n, 4)), u_raw, np.zeros((n, 4))
    )
    np.testing.assert_allclose(without, f0)
    np.testing.assert_allclose(with_penalty, f0 - 0.1 * 0.5)


def test_law_is_validated() -> None:
    with pytest.raises(ValueError, match="lead must be whole"):
        LearningLaw(np.ones(4), np.zeros(4), np.full(4, 1.5), None, 2, 0.0, DT)
    with pytest.raises(ValueError, match="cutoff_hz"):
        LearningLaw(np.ones(4), np.zeros(4), np.ones(4), np.full(4, 60.0), 2, 0.0, DT)
    with pytest.raises(ValueError, match="gain"):
        LearningLaw(-np.ones(4), np.zeros(4), np.ones(4), None, 2, 0.0, DT)


def test_packaged_ilc_table_equals_the_dataclass_defaults() -> None:
    packaged = tomllib.loads(resources.files("pamarm").joinpath("configs/control.toml").read_text())
    assert packaged["ilc"] == to_dict(IlcConfig())
    law = IlcConfig().law(ControlConfig().manual.array(), DT)
    theta = ControlConfig().manual.array()
    np.testing.assert_allclose(law.gain, np.array(IlcConfig().learning_rate) * (theta[:, 0] + theta[:, 3]))
    np.testing.assert_array_equal(law.lead, np.round(np.array(IlcConfig().lead_s) / DT))


def _toy_problem(iterations: int) -> IlcProblem:
    t = np.arange(120) * DT
    q = np.tile((0.3 * np.sin(2 * np.pi * t / t[-1]) ** 2)[:, None], (1, 4))
    dq = np.gradient(q, DT, axis=0)
    reference = Reference(t=t, q=q, dq=dq, ddq=np.gradient(dq, DT, axis=0))
    theta = ControlConfig().manual.array()
    return IlcProblem(reference, theta, IlcConfig().law(theta, DT), iterations, seed=3)


def test_learning_lowers_the_toy_arms_error_without_aborts() -> None:
    trials = learn_feedforward(ToyArm, _toy_problem(8))
    rmse = rmse_matrix(trials)
    assert rmse.shape == (8, 4)
    assert (rmse[-1] < 0.5 * rmse[0]).all()
    assert all(t.status == "ok" for t in trials)


def test_an_interrupted_run_resumes_to_the_uninterrupted_result(tmp_path: Path) -> None:
    problem = _toy_problem(6)
    whole = learn_feedforward(ToyArm, problem)

    def stop_after_three(trial) -> None:  # type: ignore[no-untyped-def]
        if trial.iteration == 2:
            raise KeyboardInterrupt

    with IlcStore.create(tmp_path / "run", {"x": 1}, 3) as store, pytest.raises(KeyboardInterrupt):
        learn_feedforward(ToyArm, problem, store, on_iteration=stop_after_three)
    with IlcStore.open(tmp_path / "run") as store:
        assert len(store.iterations()) == 3
        resumed = learn_feedforward(ToyArm, problem, store)
    assert len(resumed) == 6
    for a, b in zip(whole, resumed, strict=True):
        np.testing.assert_array_equal(a.feedforward, b.feedforward)
        np.testing.assert_array_equal(a.losses.pos, b.losses.pos)
        assert a.robot_seed == b.robot_seed
    with IlcStore.open(tmp_path / "run") as store, pytest.raises(StoreError, match="not trial"):
        learn_feedforward(ToyArm, _toy_problem(2), store)


def test_ilc_command_writes_its_result_and_resumes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ilc"
    assert main(["ilc", "--iterations", "2", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert np.array(result["rmse_per_iteration_deg"]).shape == (2, 4)
    assert result["aborts"] == 0 and result["rollouts"] == 4
    assert result["rmse_initial_deg"] == result["rmse_per_iteration_deg"][0]
    assert all(Path(p).is_file() for p in result["files"].values())
    with np.load(result["feedforward"]) as data:
        assert data["f"].shape == (len(data["t"]), 4) and np.abs(data["f"]).max() > 0
    assert main(["ilc", "--iterations", "3", "--out", str(out), "--json"]) == 0
    extended = json.loads(capsys.readouterr().out)
    assert extended["resumed_iterations"] == 2
    assert extended["rmse_per_iteration_deg"][:2] == result["rmse_per_iteration_deg"]
    assert main(["ilc", "--iterations", "0", "--out", str(out)]) == 2
    assert "--iterations" in capsys.readouterr().err
    assert main(["ilc", "--theta-from", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x")]) == 2
    assert "--theta-from" in capsys.readouterr().err and not (tmp_path / "x").exists()
    # pamarm render shows the learned hit: the run's θ, its feedforward and its evaluation seed
    setup = load_setup(out, default_params(out))
    assert setup.label == "learned" and setup.seed == extended["evaluation"]["seed"]
    with np.load(extended["feedforward"]) as data:
        np.testing.assert_array_equal(setup.feedforward, data["f"])
    learned, alone = hit_motion(setup), hit_motion(load_setup(out, "manual"))
    assert learned.status == alone.status == "ok" and learned.t.size == alone.t.size
    true_rmse = [np.sqrt(np.mean((m.q_des - m.q) ** 2, axis=0)) for m in (learned, alone)]
    assert true_rmse[0][1] < 0.5 * true_rmse[1][1]  # the learned feedforward shows in the picture (DoF2)
    with pytest.raises(ValueError, match="optimized needs a RUN_DIR of pamarm tune"):
        load_setup(out, "optimized")
