"""Tests of the ask/tell Bayesian optimizer (pamarm.learning.bo) and its pieces."""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
import pytest
import torch
from botorch.acquisition.analytic import _log_ei_helper
from botorch.fit import fit_gpytorch_mll
from botorch.models.transforms.outcome import Standardize
from gpytorch.mlls import ExactMarginalLogLikelihood
from scipy.optimize import minimize

import pamarm.learning.bo as bo_module
import pamarm.learning.gp as gp_module
from pamarm.learning.acquisition import (
    PosteriorLogEI,
    initial_conditions,
    log_expected_improvement,
    log_h,
    optimize_acquisition,
)
from pamarm.learning.bo import BayesianOptimizer, BOSettings
from pamarm.learning.gp import (
    ExactPosterior,
    Hyperparameters,
    build_gp,
    fit_hyperparameters,
    from_unit,
    map_loss,
    standardize,
    to_unit,
    warp_targets,
)
from pamarm.learning.lbfgsb import minimize_box, minimize_boxes

Objective = Callable[[np.ndarray], float]
BOX3 = np.array([[-1.0, 2.0], [0.0, 10.0], [5.0, 6.0]])


def branin(x: np.ndarray) -> float:
    """Branin on [-5, 10] x [0, 15]; minimum 0.397887."""
    a, b, c, r, s, t = 1.0, 5.1 / (4 * np.pi**2), 5 / np.pi, 6.0, 10.0, 1 / (8 * np.pi)
    return float(a * (x[1] - b * x[0] ** 2 + c * x[0] - r) ** 2 + s * (1 - t) * np.cos(x[0]) + s)


HARTMANN_A = np.array(
    [
        [10, 3, 17, 3.5, 1.7, 8],
        [0.05, 10, 17, 0.1, 8, 14],
        [3, 3.5, 1.7, 10, 17, 8],
        [17, 8, 0.05, 10, 0.1, 14],
    ]
)
HARTMANN_P = 1e-4 * np.array(
    [
        [1312, 1696, 5569, 124, 8283, 5886],
        [2329, 4135, 8307, 3736, 1004, 9991],
        [2348, 1451, 3522, 2883, 3047, 6650],
        [4047, 8828, 8732, 5743, 1091, 381],
    ]
)
HARTMANN_ALPHA = np.array([1.0, 1.2, 3.0, 3.2])


def hartmann6(x: np.ndarray) -> float:
    """Hartmann-6 on [0, 1]^6; minimum -3.32237."""
    return float(-HARTMANN_ALPHA @ np.exp(-(HARTMANN_A * (x - HARTMANN_P) ** 2).sum(axis=1)))


def quadratic(x: np.ndarray) -> float:
    """A smooth bowl on BOX3."""
    return float(((x - BOX3.mean(axis=1)) ** 2).sum())


def _fill(opt: BayesianOptimizer, f: Objective, n: int) -> None:
    for _ in range(n):
        x = opt.ask()
        opt.tell(x, f(x))


def _inside(x: np.ndarray, bounds: np.ndarray) -> bool:
    return bool(np.all(x >= bounds[:, 0]) and np.all(x <= bounds[:, 1]))


# ------------------------------------------------------------------ shapes and input validation


def test_ask_shape_dtype_and_bounds_in_design_and_model_phase() -> None:
    opt = BayesianOptimizer(BOX3, seed=3, n_initial=4)
    for _ in range(7):
        x = opt.ask()
        assert x.shape == (3,) and x.dtype == np.float64 and _inside(x, BOX3)
        opt.tell(x, quadratic(x))
    assert opt.X.shape == (7, 3) and opt.y.shape == (7,) and not opt.failed.any()
    assert opt.best_y == opt.y.min() and np.array_equal(opt.best_x, opt.X[np.argmin(opt.y)])


def test_unit_cube_map_round_trips_and_maps_the_corners_onto_the_bounds() -> None:
    u = np.random.default_rng(0).random((50, 3))
    np.testing.assert_allclose(to_unit(from_unit(u, BOX3), BOX3), u, atol=1e-14)
    np.testing.assert_array_equal(from_unit(np.zeros(3), BOX3), BOX3[:, 0])
    np.testing.assert_array_equal(from_unit(np.ones(3), BOX3), BOX3[:, 1])


def test_proposals_lie_in_the_unit_cube_before_any_clipping(monkeypatch) -> None:
    """The design and the acquisition optimum are inside the cube on their own: ``ask`` with an
    unclipped map from the unit cube still stays inside the bounds (a clip cannot hide a bug)."""
    monkeypatch.setattr(bo_module, "from_unit", lambda u, b: b[:, 0] + u * (b[:, 1] - b[:, 0]))
    opt = BayesianOptimizer(BOX3, seed=5, n_initial=4, num_restarts=2, raw_samples=64, local_samples=32)
    points = []
    for _ in range(9):
        x = opt.ask()
        points.append(x)
        opt.tell(x, quadratic(x))
    inside = [(x >= BOX3[:, 0]).all() and (x <= BOX3[:, 1]).all() for x in points]
    assert inside == [True] * len(points)
    # The model phase proposes points other than the design's (the acquisition was optimized).
    assert len({tuple(x) for x in points}) == len(points)


def test_a_failed_gp_fit_is_logged_and_counted(monkeypatch, caplog) -> None:
    opt = BayesianOptimizer(BOX3, seed=6, n_initial=4)
    _fill(opt, quadratic, 4)

    def not_positive_definite(*args, **kwargs):
        raise np.linalg.LinAlgError("the kernel matrix is not positive definite")

    monkeypatch.setattr(gp_module, "map_loss", not_positive_definite)
    with caplog.at_level(logging.WARNING, logger="pamarm.learning.bo"):
        x = opt.ask()
    assert _inside(x, BOX3) and opt.fit_failures == 1
    assert "GP fit on 4 trial(s) failed" in caplog.text
    monkeypatch.undo()
    opt.tell(x, quadratic(x))
    opt.ask()
    assert opt.fit_failures == 1  # a fit that works is not counted


def test_initial_points_come_first() -> None:
    x0 = np.array([0.5, 5.0, 5.5])
    opt = BayesianOptimizer(BOX3, seed=0, initial_points=x0)
    assert np.array_equal(opt.ask(), x0)
    opt.tell(x0, 1.0)
    assert not np.array_equal(opt.ask(), x0)


@pytest.mark.parametrize(
    ("bounds", "message"),
    [
        (np.array([0.0, 1.0]), r"shape \(D, 2\)"),
        (np.zeros((2, 3)), r"shape \(D, 2\)"),
        (np.array([[0.0, 1.0], [2.0, 2.0]]), "row 1 needs lower < upper"),
        (np.array([[0.0, 1.0], [3.0, 2.0], [0, 1]]), "row 1 needs lower < upper"),
        (np.array([[0.0, np.inf]]), "row 0 is not finite"),
        (np.array([[0.0, 1.0], [np.nan, 1.0]]), "row 1 is not finite"),
    ],
)
def test_bad_bounds_are_refused(bounds: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        BayesianOptimizer(bounds)


def test_bad_tell_is_refused_with_a_message() -> None:
    opt = BayesianOptimizer(BOX3, seed=0)
    x = opt.ask()
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        opt.tell(x[:2], 1.0)
    with pytest.raises(ValueError, match=r"outside the bounds in dimension\(s\) \[1\]"):
        opt.tell(np.array([0.0, 11.0, 5.5]), 1.0)
    with pytest.raises(ValueError, match="not finite"):
        opt.tell(np.array([0.0, np.nan, 5.5]), 1.0)
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match="not finite; tell an aborted trial with failed=True"):
            opt.tell(x, bad)
    with pytest.raises(ValueError, match="y is None"):
        opt.tell(x, None)
    with pytest.raises(ValueError, match="failed trial has no value"):
        opt.tell(x, 1.0, failed=True)
    assert opt.X.shape == (0, 3)  # nothing refused was recorded
    with pytest.raises(ValueError, match="unknown output warp"):
        BayesianOptimizer(BOX3, output_warp="sqrt")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="initial_points row is outside"):
        BayesianOptimizer(BOX3, initial_points=np.array([0.0, 0.0, 0.0]))


# ------------------------------------------------------------------------------ determinism


def test_same_seed_same_data_same_point_and_no_global_rng_dependence() -> None:
    a = BayesianOptimizer(BOX3, seed=7, n_initial=4)
    _fill(a, quadratic, 7)
    b = BayesianOptimizer(BOX3, seed=7, n_initial=4)
    for x, y in zip(a.X, a.y, strict=True):
        b.tell(x, y)
    torch.manual_seed(123)
    np.random.seed(123)
    xa = a.ask()
    torch.rand(10)
    state = torch.get_rng_state()
    xb = b.ask()
    assert torch.equal(state, torch.get_rng_state())  # ask neither reads nor advances the global RNG
    assert np.array_equal(xa, xb) and np.array_equal(a.ask(), xa)  # identical, and ask is idempotent
    assert not np.array_equal(BayesianOptimizer(BOX3, seed=8, n_initial=4).ask(), a.X[0])


def test_rebuilt_from_history_asks_the_same_point() -> None:
    """A run resumed by re-telling its trials (incl. failures) continues bit-identically (one fit chain)."""
    lived = BayesianOptimizer(BOX3, seed=1, n_initial=4, refit_every=5)
    for i in range(11):  # passes checkpoints 4 and 9, whose fits the rebuilt optimizer recomputes
        x = lived.ask()
        if i == 6:
            lived.tell(x, None, failed=True)
        else:
            lived.tell(x, quadratic(x))
    rebuilt = BayesianOptimizer(BOX3, seed=1, n_initial=4, refit_every=5)
    for x, y, failed in zip(lived.X, lived.y, lived.failed, strict=True):
        rebuilt.tell(x, None if failed else y, failed=failed)
    assert np.array_equal(rebuilt.ask(), lived.ask())
    # the later checkpoint 9 converges from the chain's fit at 8 (not from the prior modes)
    data = lived.posterior(9)
    from_chain, _ = fit_hyperparameters(data.train_u, data.train_z, lived.posterior(8).hyperparameters)
    np.testing.assert_array_equal(data.hyperparameters.vector(), from_chain.vector())
    # between checkpoints each warm fit continues the previous ask's: 9 (checkpoint) -> 10 -> 11
    fit = lived.posterior(9).hyperparameters
    for n in (10, 11):
        data = lived.posterior(n)
        fit, _ = fit_hyperparameters(data.train_u, data.train_z, fit, maxiter=lived.settings.warm_maxiter)
    np.testing.assert_array_equal(rebuilt.posterior().hyperparameters.vector(), fit.vector())


def test_refit_maxiter_caps_the_checkpoint_fit() -> None:
    capped = BayesianOptimizer(BOX3, seed=2, n_initial=4, refit_maxiter=1)
    _fill(capped, quadratic, 9)  # checkpoints at n = 4, 14, ... (n_initial 4, refit_every 10)
    data = capped.posterior(4)
    one_step, _ = fit_hyperparameters(data.train_u, data.train_z, Hyperparameters.prior_modes(3), maxiter=1)
    full, _ = fit_hyperparameters(data.train_u, data.train_z, Hyperparameters.prior_modes(3))
    np.testing.assert_array_equal(data.hyperparameters.vector(), one_step.vector())
    assert not np.allclose(one_step.vector(), full.vector())


# --------------------------------------------------------------------------------- failures


def test_failed_trials_are_imputed_with_the_worst_finite_value() -> None:
    opt = BayesianOptimizer(BOX3, seed=2, n_initial=4)
    opt.tell(opt.ask(), None, failed=True)  # the very first trial fails: kept out, design goes on
    assert np.isnan(opt.imputed_y()).all() and opt.best_x is None and opt.best_y is None
    opt.tell(opt.ask(), None, failed=True)
    for _ in range(4):  # past n_initial, but the design continues until two finite values exist
        x = opt.ask()
        assert _inside(x, BOX3)
        opt.tell(x, None, failed=True)
    values = [3.0, 1.0]
    for v in values:
        opt.tell(opt.ask(), v)
    np.testing.assert_array_equal(opt.imputed_y(), [3.0] * 6 + values)
    for _ in range(2):  # model phase: failures mixed with huge and negative values
        x = opt.ask()
        assert np.isfinite(x).all() and _inside(x, BOX3)
        opt.tell(x, None, failed=True)
        opt.tell(opt.ask(), 1e7)
        opt.tell(opt.ask(), -2.0)
    imputed = opt.imputed_y()
    assert np.isfinite(imputed).all()
    assert np.all(imputed[opt.failed] == 1e7)  # recomputed: tracks the new worst value
    assert opt.best_y == -2.0
    assert _inside(opt.ask(), BOX3)


def test_extreme_dynamic_range_and_any_sign() -> None:
    for shift in (0.0, -1e6):
        opt = BayesianOptimizer(BOX3, seed=4, n_initial=4)
        for _ in range(7):
            x = opt.ask()
            assert np.isfinite(x).all() and _inside(x, BOX3)
            opt.tell(x, 10.0 ** (8 * quadratic(x) / 30.0) - 1.0 + shift)  # spans ~8 decades


@pytest.mark.parametrize("method", ["none", "log", "copula", "auto"])
def test_warps_are_monotone_finite_and_shift_scale_invariant(method: str) -> None:
    y = np.array([3.0, -1.0, 1e9, 0.0, 0.0, 2.5, 7.0])
    z = warp_targets(y, method)
    assert np.isfinite(z).all() and np.all(np.diff(z[np.argsort(y)]) >= 0) and np.argmin(z) == np.argmin(y)
    zs = warp_targets(5.0 * y - 3.0, method)  # after standardization, the same as z
    np.testing.assert_allclose((zs - zs.mean()) / zs.std(), (z - z.mean()) / z.std(), atol=1e-9)
    assert np.isfinite(warp_targets(np.full(4, 2.0), method)).all()


# ------------------------------------------------------------------------- optimization quality


def _bo_regret(f: Objective, bounds: np.ndarray, budget: int, seed: int, f_star: float) -> float:
    opt = BayesianOptimizer(bounds, seed=seed)
    _fill(opt, f, budget)
    return opt.best_y - f_star


def _random_regret(f: Objective, bounds: np.ndarray, budget: int, seed: int, f_star: float) -> float:
    x = np.random.default_rng(seed).uniform(bounds[:, 0], bounds[:, 1], size=(budget, bounds.shape[0]))
    return min(f(xi) for xi in x) - f_star


@pytest.mark.parametrize(
    ("f", "bounds", "budget", "f_star", "factor"),
    [
        (branin, np.array([[-5.0, 10.0], [0.0, 15.0]]), 20, 0.397887, 0.1),
        (hartmann6, np.array([[0.0, 1.0]] * 6), 30, -3.32237, 1.0),
    ],
    ids=["branin", "hartmann6"],
)
def test_beats_random_search(
    f: Objective, bounds: np.ndarray, budget: int, f_star: float, factor: float
) -> None:
    """Median regret over 3 seeds below ``factor`` x random search's median (200 seeds), same budget."""
    bo = [_bo_regret(f, bounds, budget, s, f_star) for s in range(3)]
    rs = [_random_regret(f, bounds, budget, s, f_star) for s in range(200)]
    assert np.median(bo) < factor * np.median(rs)


# ------------------------------------------------------- the fast path against BoTorch's model


def _gp_data(n: int = 40, dim: int = 4, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, dim, generator=g, dtype=torch.float64)
    z = torch.sin(5.0 * u).sum(-1, keepdim=True) + 0.1 * torch.randn(n, 1, generator=g, dtype=torch.float64)
    return u, z


HP4 = Hyperparameters(0.3, 0.02, 1.7, np.array([0.1, 0.4, 0.9, 1.5]))


def test_exact_posterior_and_logei_equal_botorch_at_fixed_hyperparameters() -> None:
    u, z = _gp_data()
    posterior = ExactPosterior(u, z, HP4)
    model = posterior.model()
    assert Hyperparameters.of_model(model).vector() == pytest.approx(HP4.vector(), abs=0.0)
    x = torch.rand(64, 1, 4, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    x = torch.cat([x, u[:3].unsqueeze(-2)])  # training points too (smallest variance)
    x_np = x.squeeze(-2).numpy()
    reference = model.posterior(x)
    mean, variance = posterior.mean_and_variance(x_np)
    np.testing.assert_allclose(mean, reference.mean.squeeze().detach().numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(variance, reference.variance.squeeze().detach().numpy(), rtol=1e-9)
    best = float(z.min())
    acqf = PosteriorLogEI(posterior, best)
    theirs = log_expected_improvement(model, best)(x)
    np.testing.assert_allclose(acqf(x_np), theirs.detach().numpy(), rtol=1e-10, atol=1e-10)
    value, grad = acqf.value_and_gradient(x_np)
    np.testing.assert_allclose(value, theirs.detach().numpy(), rtol=1e-10, atol=1e-10)
    # ... and so are the closed-form gradients the acquisition optimizer follows (autograd's, BoTorch's)
    xb = x.clone().requires_grad_(True)
    log_expected_improvement(model, best)(xb).sum().backward()
    np.testing.assert_allclose(grad, xb.grad.squeeze(-2).numpy(), rtol=1e-8, atol=1e-9)
    _, _, d_mean, d_variance = posterior.mean_and_variance_with_gradient(x_np[:8])
    for moment, ours in (("mean", d_mean), ("variance", d_variance)):
        xm = x[:8].clone().requires_grad_(True)
        getattr(model.posterior(xm), moment).sum().backward()
        np.testing.assert_allclose(ours, xm.grad.squeeze(-2).numpy(), rtol=1e-8, atol=1e-10)


def test_log_h_and_its_derivative_equal_botorchs_log_ei_helper() -> None:
    t = np.concatenate([-np.logspace(-3, 3, 120), np.linspace(-5.0, 5.0, 101), np.logspace(-3, 3, 60)])
    tt = torch.tensor(t, requires_grad=True)
    reference = _log_ei_helper(tt)
    reference.sum().backward()
    value, slope = log_h(t)
    np.testing.assert_allclose(value, reference.detach().numpy(), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(slope, tt.grad.numpy(), rtol=1e-8)
    # the far tail, where autograd through BoTorch's form cancels: its value, and h'/h ~ -t - 2/t
    far = -np.logspace(3.5, 9, 30)
    np.testing.assert_allclose(log_h(far)[0], _log_ei_helper(torch.tensor(far)).numpy(), rtol=1e-14)
    np.testing.assert_allclose(log_h(far)[1], -far - 2.0 / far, rtol=1e-12)
    assert np.isfinite(log_h(np.array([-1e150, 40.0]))[1]).all()


def test_acquisition_optimum_beats_every_start_and_stays_in_the_cube() -> None:
    u, z = _gp_data()
    acqf = PosteriorLogEI(ExactPosterior(u, z, HP4), float(z.min()))
    best_u = u.numpy()[np.argsort(z[:, 0].numpy())[:4]]
    starts = initial_conditions(acqf, best_u, n_raw=64, n_local=32, n_restarts=4, seed=3)
    assert starts.shape == (4, 4)
    point, value = optimize_acquisition(acqf, starts, maxiter=50)
    assert point.shape == (4,) and ((point >= 0.0) & (point <= 1.0)).all()
    assert value == pytest.approx(float(acqf(point[None])[0]), rel=1e-12)
    assert value > acqf(starts).max()


@pytest.mark.parametrize("maxiter", [3, 50, 15000])
def test_minimize_box_takes_scipys_l_bfgs_b_iterates(maxiter: int) -> None:
    """Same points as ``minimize(method="L-BFGS-B")``, bit for bit: on LogEI over a box with several
    starts (iterations capped or not), and on the MAP loss with one-sided bounds (inf above, none on c)."""
    u, z = _gp_data()
    acqf = PosteriorLogEI(ExactPosterior(u, z, HP4), float(z.min()))
    starts = initial_conditions(acqf, u.numpy()[:4], n_raw=64, n_local=32, n_restarts=4, seed=3)

    def negative_sum(x: np.ndarray) -> tuple[float, np.ndarray]:
        value, grad = acqf.value_and_gradient(x.reshape(starts.shape))
        return -float(value.sum()), -grad.reshape(-1)

    ours = minimize_box(
        negative_sum, starts.reshape(-1), np.zeros(starts.size), np.ones(starts.size), maxiter=maxiter
    )
    scipys = minimize(negative_sum, starts.reshape(-1), jac=True, method="L-BFGS-B",
                      bounds=[(0.0, 1.0)] * starts.size, options={"maxiter": maxiter})  # fmt: skip
    assert np.array_equal(ours.x, scipys.x) and ours.fun == scipys.fun and ours.nit == scipys.nit
    assert ours.converged == scipys.success and (maxiter > 3 or not ours.converged)
    un, zs = u.numpy(), standardize(z.numpy())[0]
    lower = np.array([-np.inf, 1e-6, 1e-4] + [0.025] * 4)
    x0 = Hyperparameters.prior_modes(4).vector()
    ours = minimize_box(lambda x: map_loss(x, un, zs), x0, lower, np.full(7, np.inf), maxiter=maxiter)
    bounds = [(lo if np.isfinite(lo) else None, None) for lo in lower]
    scipys = minimize(lambda x: map_loss(x, un, zs), x0, jac=True, method="L-BFGS-B",
                      bounds=bounds, options={"maxiter": maxiter})  # fmt: skip
    assert np.array_equal(ours.x, scipys.x) and ours.fun == scipys.fun and ours.nit == scipys.nit


def test_minimize_boxes_solves_each_start_as_its_own_problem() -> None:
    """Side by side, each start takes the iterates of scipy's L-BFGS-B on it alone (a row-wise function,
    so batching changes no rounding), finished ones drop out of the batch, and results keep start order."""

    def rosenbrock(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # rows (k, 3)
        a, b = x[:, :-1], x[:, 1:]
        value = (100.0 * (b - a**2) ** 2 + (1.0 - a) ** 2).sum(1)
        grad = np.zeros_like(x)
        grad[:, :-1] += -400.0 * a * (b - a**2) - 2.0 * (1.0 - a)
        grad[:, 1:] += 200.0 * (b - a**2)
        return value, grad

    starts = np.array([[-1.5, 2.0, 0.5], [0.9, 0.8, 0.7], [1.9, -1.9, 1.0], [0.0, 0.0, 0.0]])
    lower, upper = np.full(3, -2.0), np.array([2.0, 2.0, 0.6])
    batch_sizes: list[int] = []

    def counted(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        batch_sizes.append(x.shape[0])
        return rosenbrock(x)

    results = minimize_boxes(counted, starts, lower, upper, maxiter=200)
    for start, result in zip(starts, results, strict=True):
        bounds = list(zip(lower, upper, strict=True))
        alone = minimize(lambda x: tuple(a[0] for a in rosenbrock(x[None])), start, jac=True,
                         method="L-BFGS-B", bounds=bounds, options={"maxiter": 200})  # fmt: skip
        assert np.array_equal(result.x, alone.x) and result.nit == alone.nit and result.nfev == alone.nfev
    assert len(batch_sizes) == max(r.nfev for r in results) and batch_sizes[0] == 4 and batch_sizes[-1] < 4
    assert sum(batch_sizes) == sum(r.nfev for r in results)


def test_map_loss_and_gradient_equal_gpytorch_marginal_likelihood_plus_priors() -> None:
    u, z = _gp_data(n=30)
    model = ExactPosterior(u, z, HP4).model().train()
    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    loss = -mll(model(*model.train_inputs), model.train_targets)
    loss.backward()
    raw = [
        model.mean_module.raw_constant,
        model.likelihood.noise_covar.raw_noise,
        model.covar_module.raw_outputscale,
        model.covar_module.base_kernel.raw_lengthscale,
    ]
    reference_grad = np.concatenate([p.grad.reshape(-1).numpy() for p in raw])  # raw = value (no transform)
    value, grad = map_loss(HP4.vector(), u.numpy(), standardize(z.numpy())[0])
    assert value == pytest.approx(float(loss), rel=1e-12)
    np.testing.assert_allclose(grad, reference_grad, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "z", [_gp_data()[1][:, 0].numpy(), np.full(5, 2.0), np.array([3.0])], ids=["data", "flat", "one"]
)
def test_standardize_equals_botorchs_standardize(z: np.ndarray) -> None:
    transform = Standardize(m=1)
    reference, _ = transform(torch.from_numpy(z).unsqueeze(-1))
    zs, mean, std = standardize(z)
    np.testing.assert_allclose(zs, reference[:, 0].numpy(), rtol=1e-14, atol=1e-15)
    assert mean == pytest.approx(float(transform.means), rel=1e-15)
    assert std == pytest.approx(float(transform.stdvs), rel=1e-15)


def test_fit_reaches_the_hyperparameters_of_botorchs_fit() -> None:
    u, z = _gp_data(n=30)
    model = build_gp(u, z)
    fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
    fitted, ok = fit_hyperparameters(u, z, Hyperparameters.prior_modes(4))
    assert ok
    # Both stop at L-BFGS-B's relative-reduction test (ftol 2.2e-9), so the end points differ along the
    # flat directions of the loss by what rounding in the gradient does to the path: compare the loss
    # tightly and the hyperparameters loosely.
    theirs = Hyperparameters.of_model(model).vector()
    u_np, zs = u.numpy(), standardize(z.numpy())[0]
    assert map_loss(fitted.vector(), u_np, zs)[0] == pytest.approx(map_loss(theirs, u_np, zs)[0], rel=1e-8)
    np.testing.assert_allclose(fitted.vector(), theirs, rtol=5e-4, atol=1e-6)


def test_fit_in_log_coordinates_takes_fewer_evaluations_than_in_raw_values(monkeypatch) -> None:
    """The fit searches ``[c, log s_n, log s_f, log l]``: the raw-value search's minimum, 3x+ cheaper."""
    u, z = _gp_data(n=30)
    u_np, zs = u.numpy(), standardize(z.numpy())[0]
    reference = gp_module.map_loss
    calls: list[int] = []

    def counted(*args: np.ndarray) -> tuple[float, np.ndarray]:
        calls.append(1)
        return reference(*args)

    monkeypatch.setattr(gp_module, "map_loss", counted)
    fitted, ok = fit_hyperparameters(u, z, Hyperparameters.prior_modes(4))
    start = Hyperparameters.prior_modes(4).vector()
    raw = minimize_box(lambda x: reference(x, u_np, zs), start, gp_module._floors(4), np.full(7, np.inf))
    assert ok and raw.converged
    assert reference(fitted.vector(), u_np, zs)[0] <= raw.fun + 1e-9
    assert 3 * len(calls) < raw.nfev


def test_ask_uses_the_posterior_of_the_told_trials() -> None:
    opt = BayesianOptimizer(BOX3, seed=3, n_initial=4)
    _fill(opt, quadratic, 6)
    posterior = opt.posterior()
    assert posterior.train_u.shape == (6, 3)
    with pytest.raises(ValueError, match="two trials with a finite value"):
        BayesianOptimizer(BOX3).posterior()


def test_settings_are_one_validated_record() -> None:
    opt = BayesianOptimizer(BOX3, seed=0, num_restarts=2)
    assert opt.settings == BOSettings(n_initial=6, num_restarts=2)  # n_initial resolved: max(5, 2 D)
    assert BayesianOptimizer(BOX3, settings=opt.settings).settings == opt.settings
    for bad in ({"refit_every": 0}, {"acq_maxiter": 2.5}, {"num_threads": True}):
        with pytest.raises(ValueError, match=f"{next(iter(bad))} must be an integer >= 1"):
            BOSettings(**bad)
    with pytest.raises(TypeError, match="unknown BayesianOptimizer setting"):
        BayesianOptimizer(BOX3, num_restart=2)
