"""Round 5 of issue 36's levers: model levers of the shipped qLogNEHVI search (docs/results/mobo/).

The harness of ``screen_round4.py`` (its ``setting``, ``job`` and ``screen``: per (DoF, seed),
seeds 0-9, one 60-rollout run, the trials before the first changed one told from the shipped
run's cached jobs, judged against the cached Algorithm 1 jobs of the same seeds), with variants
that change the search's **models** from trial 14 on (the 14-trial design is told as cached;
``localK`` from trial ``60 - K``, ``A+B`` composes two):

* ``logloss``: the objectives' models on ``z = log(min(y, y_min + 3 delta))`` (shipped: ``log(min(y
  - y_min, 3 delta) + delta)``, ``delta`` the median gap ``y - y_min`` either way): the log of the
  loss itself (positive RMSEs), so the resolution near the front is that of ``y``'s decades, with
  the shipped cap; the acquisition's map back to losses ``g(z) = exp(z) / r``.
  ``logloss-all``: the exploitation's model (the weighted sum) too.
* ``lognocap``: the objectives' models on ``z = log(y)``: BoTorch's ``Log`` then ``Standardize``
  outcome chain, no cap.
* ``boxcox``: the objectives' models on the Box-Cox transform ``z = (y^lambda - 1) / lambda`` of the
  losses (``log y`` at ``lambda = 0``), ``lambda`` its maximum-likelihood value on the trials
  (``scipy.stats.boxcox_llf`` maximized, within :data:`BOX_COX_RANGE`), refitted at every ask; the
  acquisition's losses ``g(z) = (1 + lambda z)^(1/lambda) / r``.
* ``logkpC``: the gain ``kp`` seen on a log axis, ``w(u) = log(1 + C u) / log(1 + C)`` of its unit
  coordinate ``u`` (its lower bound is 0, so a pure log is not defined), by every model of the
  search (the optimizer works in warped coordinates; ask and tell map through ``w``).
* ``kwarp``: the objectives' models see ``kp`` through a learned Kumaraswamy CDF
  ``w(u) = 1 - (1 - v^a)^b``, ``v = eps + (1 - 2 eps) u`` (BoTorch's ``Warp`` input transform),
  ``(a, b)`` shared by both models (the acquisition needs one input space) and fitted with their
  hyperparameters by MAP (the models' priors, and BoTorch's ``LogNormal(0, 0.75^0.5)`` on ``a``
  and ``b``), warm-started from the previous ask; the acquisition is maximized in warped
  coordinates and its point mapped back.
* ``matern32``, ``rbf``: every model's kernel Matérn-3/2 ``(1 + sqrt(3) r) exp(-sqrt(3) r)`` or
  the squared exponential ``exp(-r^2 / 2)`` instead of Matérn-5/2 (same priors and floors).
* ``icm``: the objectives' joint posterior samples coupled by the output correlation of an
  intrinsic coregionalization model, ``rho = e_1 . e_2 / (|e_1| |e_2|)`` of the models' whitened
  residuals ``e_m = L_m^-1 (z_m - c_m)`` (the ICM's MLE of ``B``'s correlation, ``E^T K^-1 E / n``,
  where the kernels are shared): every base sample pair ``(w_1, w_2)`` becomes ``(w_1, rho w_1 +
  sqrt(1 - rho^2) w_2)``. With every objective observed at every trial (isotopic data) and no
  observation noise an ICM's posterior means are those of independent models with its shared
  kernel (autokrigeability), so its lever is the samples' correlation.
* ``localK``: the last ``K`` of the 24 exploitation trials on the front's ends (``L_pos``,
  ``L_vel`` in turn, round 4's ``lastK``), each by LogEI on a **local** model: a GP fitted only on
  the trials inside a box of side :data:`LOCAL_SIDE` (unit cube) around that objective's best
  trial, the box its unit cube (TuRBO's local model, fixed side), asked inside it.
* ``trend``: the objectives' models with a linear mean ``m(u) = b_0 + b . (u - 1/2)``: ``b`` the
  ridge estimate on the standardized warped targets (penalty :data:`TREND_RIDGE` on the slopes,
  intercept free), the GP fitted on the residuals, the trend added back to the posterior mean
  (and ``b`` to its gradient): a plug-in of universal kriging's mean.

    python docs/results/mobo/screen_round5.py --jobs JOBS --out OUT VARIANT [VARIANT ...]
    python docs/results/mobo/screen_round5.py --jobs JOBS --out OUT --collect levers_round5.json
    python docs/results/mobo/screen_round5.py --jobs JOBS --out OUT --check matern32   # or rbf, kwarp
    python docs/results/mobo/screen_round5.py --jobs JOBS --out OUT --warp-fit   # after kwarp

``shipped`` (round 4's: the shipped search's last 24 trials rerun) is the paired baseline;
``--collect`` writes every ``OUT/VARIANT.json`` of :data:`DESCRIPTIONS` with the per-seed
differences from ``shipped``'s ratios and the objectives' correlation in the shipped jobs;
``--check`` compares a patched kernel's posterior with GPyTorch's kernel of the same name in
BoTorch's model (``kwarp``: the warp with BoTorch's ``Warp``), and the gradients with central
differences; ``--warp-fit`` tells ``kwarp``'s jobs again to see where its fits put ``kp``.

One kernel variant per process (it replaces ``pamarm.learning.gp``'s compiled kernel functions).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import types
from pathlib import Path

import numpy as np
import scipy.optimize
import scipy.stats
import torch
from numba import njit
from scipy.linalg.lapack import dpotri, dpotrs

sys.path.insert(0, str(Path(__file__).resolve().parent))
import screen_round4 as r4

import pamarm.learning.acquisition as acq_module
import pamarm.learning.gp as gp_module
from pamarm.control.params import load_control_config
from pamarm.learning.acquisition import LossUnits
from pamarm.learning.bo import BayesianOptimizer
from pamarm.learning.gp import ExactPosterior, log_warp_scale, to_unit
from pamarm.learning.imputation import impute_failed
from pamarm.learning.lbfgsb import minimize_box

bench = r4.bench
TREND_RIDGE = 1.0
"""Ridge penalty of the trend's slopes (unit-cube inputs, standardized targets)."""
BOX_COX_RANGE = (-1.0, 1.0)
"""The range searched for the Box-Cox ``lambda`` (-1: reciprocal, 0: log, 1: linear)."""
LOCAL_SIDE = 0.5
"""Side of ``localK``'s box, a fraction of each parameter's range."""
LOCAL_MIN_TRIALS = 4
"""Fewer trials inside the box: ``localK`` asks the objective's global model."""


# ----------------------------------------------------------------------------- output transforms


def log_loss(y: np.ndarray, cap: bool) -> np.ndarray:
    """``log(min(y, y_min + 3 delta))`` (``cap``) or ``log(y)`` of positive losses ``y`` (n,)."""
    y = np.asarray(y, dtype=np.float64)
    if cap:
        y_min, delta = log_warp_scale(y)
        y = np.minimum(y, y_min + 3.0 * delta)
    return np.log(y)


def use_log_loss(opt, cap: bool, exploitation: bool) -> None:  # type: ignore[no-untyped-def]
    """The objectives' models (and with ``exploitation`` the weighted sum's) on :func:`log_loss`;
    the acquisition's losses ``g(z) = exp(z) / r``."""

    def training_data(model, n: int):  # type: ignore[no-untyped-def]
        y = impute_failed(np.array(model._y[:n]))
        u = to_unit(np.array(model._x[:n]), model.bounds)
        return torch.from_numpy(u), torch.from_numpy(log_loss(y, cap)).unsqueeze(-1)

    for model in opt.models + ([opt.scalarized] if exploitation else []):
        model._training_data = types.MethodType(training_data, model)
    m = opt.n_objectives
    opt.loss_units = lambda n=None, reference=None: LossUnits(
        np.zeros(m), opt.reference if reference is None else reference, np.ones(m, dtype=bool)
    )


def box_cox_lambda(y: np.ndarray) -> float:
    """The maximum-likelihood Box-Cox ``lambda`` of positive losses ``y`` (n,), in :data:`BOX_COX_RANGE`."""
    y = np.asarray(y, dtype=np.float64)
    found = scipy.optimize.minimize_scalar(
        lambda lam: -scipy.stats.boxcox_llf(lam, y), bounds=BOX_COX_RANGE, method="bounded"
    )
    return float(found.x)


def box_cox(y: np.ndarray, lam: float) -> np.ndarray:
    """``(y^lambda - 1) / lambda`` (``log y`` at ``lambda = 0``)."""
    return np.log(y) if lam == 0.0 else np.expm1(lam * np.log(y)) / lam


def box_cox_inverse(z: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(y, dy/dz)`` of :func:`box_cox`'s inverse ``y = (1 + lambda z)^(1/lambda)`` (elementwise,
    ``lambda`` broadcast; ``1 + lambda z`` floored at 1e-12 beyond the transform's range)."""
    lam = np.broadcast_to(lam, z.shape)
    base = np.maximum(1.0 + lam * z, 1e-12)
    safe = np.where(lam == 0.0, 1.0, lam)
    y = np.where(lam == 0.0, np.exp(z), np.exp(np.log(base) / safe))
    return y, np.where(lam == 0.0, y, y / base)


@dataclasses.dataclass(frozen=True)
class BoxCoxUnits(LossUnits):
    """:class:`~pamarm.learning.acquisition.LossUnits` of Box-Cox models: ``g(z) = box_cox^-1(z) / r``."""

    lam: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))

    def value(self, z: np.ndarray) -> np.ndarray:
        return box_cox_inverse(z, self.lam)[0] / self.reference

    def slope(self, z: np.ndarray) -> np.ndarray:
        return box_cox_inverse(z, self.lam)[1] / self.reference


def use_box_cox(opt) -> None:  # type: ignore[no-untyped-def]
    """The objectives' models on :func:`box_cox` with :func:`box_cox_lambda` of their trials."""

    def training_data(model, n: int):  # type: ignore[no-untyped-def]
        y = impute_failed(np.array(model._y[:n]))
        u = to_unit(np.array(model._x[:n]), model.bounds)
        z = box_cox(y, box_cox_lambda(y))
        return torch.from_numpy(u), torch.from_numpy(z).unsqueeze(-1)

    for model in opt.models:
        model._training_data = types.MethodType(training_data, model)
    m = opt.n_objectives

    def loss_units(n=None, reference=None):  # type: ignore[no-untyped-def]
        lam = np.array([box_cox_lambda(impute_failed(model.y[:n])) for model in opt.models])
        ref = opt.reference if reference is None else reference
        return BoxCoxUnits(np.zeros(m), ref, np.ones(m, dtype=bool), lam)

    opt.loss_units = loss_units


# ----------------------------------------------------------------------------- input warp


class WarpedGain:
    """An optimizer on the unit cube with ``kp`` (coordinate 0) warped by ``w(u) = log(1 + C u) /
    log(1 + C)``, asked and told in the box ``bounds`` (D, 2)."""

    def __init__(self, opt, bounds: np.ndarray, c: float) -> None:  # type: ignore[no-untyped-def]
        self.opt, self.lo, self.span, self.c = opt, bounds[:, 0], bounds[:, 1] - bounds[:, 0], c

    def warp(self, x: np.ndarray) -> np.ndarray:
        t = np.clip((np.asarray(x, dtype=np.float64) - self.lo) / self.span, 0.0, 1.0)
        t[0] = math.log1p(self.c * t[0]) / math.log1p(self.c)
        return t

    def unwarp(self, t: np.ndarray) -> np.ndarray:
        u = np.array(t, dtype=np.float64)
        u[0] = math.expm1(u[0] * math.log1p(self.c)) / self.c
        return np.clip(self.lo + u * self.span, self.lo, self.lo + self.span)

    def ask(self) -> np.ndarray:
        return self.unwarp(self.opt.ask())

    def tell(self, x: np.ndarray, y, failed: bool = False) -> None:  # type: ignore[no-untyped-def]
        self.opt.tell(self.warp(x), y, failed=failed)


def warped_gain_optimizer(s: bench.Setting, dof: int, seed: int, c: float) -> WarpedGain:
    """The shipped search (``make_method``) on the warped unit cube of :class:`WarpedGain`."""
    bounds = s.bounds(dof)
    unit = dataclasses.replace(s, lower=np.zeros_like(s.lower), upper=np.ones_like(s.upper))
    shell = WarpedGain(None, bounds, c)
    manual = s.theta_manual.copy()
    manual[dof] = shell.warp(manual[dof])
    unit = dataclasses.replace(unit, theta_manual=manual)
    shell.opt = bench.make_method("qlognehvi", unit, dof, seed, r4.BUDGET)
    return shell


KUMARASWAMY_PRIOR = (0.0, math.sqrt(0.75))
"""``(loc, scale)`` of BoTorch's ``Warp`` log-normal priors on the concentrations ``a``, ``b``."""
KUMARASWAMY_EPS = 1e-7
"""Inputs are clipped to ``[eps, 1 - eps]`` before the warp (BoTorch's ``Warp`` eps)."""
KUMARASWAMY_RANGE = (math.log(0.05), math.log(20.0))
"""Bounds of ``log a``, ``log b`` in the fit."""
KUMARASWAMY_MAXITER = 60
"""L-BFGS-B iterations of each ask's joint fit (warm-started)."""


def kumaraswamy(u: np.ndarray, a: float, b: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(w, dw/da, dw/db)`` of ``w(u) = 1 - (1 - v^a)^b``, ``v = eps + (1 - 2 eps) u``, at ``u`` (n,)
    (BoTorch's ``Warp`` with bounds ``[0, 1]``, ``concentration1 = a``, ``concentration0 = b``)."""
    v = KUMARASWAMY_EPS + (1.0 - 2.0 * KUMARASWAMY_EPS) * np.asarray(u, dtype=np.float64)
    va = v**a
    rest = 1.0 - va
    return 1.0 - rest**b, b * rest ** (b - 1.0) * va * np.log(v), -(rest**b) * np.log(rest)


def kumaraswamy_inverse(w: np.ndarray, a: float, b: float) -> np.ndarray:
    """The inverse of :func:`kumaraswamy`: ``v = (1 - (1 - w)^(1/b))^(1/a)``,
    ``u = (v - eps) / (1 - 2 eps)``."""
    v = (1.0 - (1.0 - np.clip(w, 0.0, 1.0)) ** (1.0 / b)) ** (1.0 / a)
    return np.clip((v - KUMARASWAMY_EPS) / (1.0 - 2.0 * KUMARASWAMY_EPS), 0.0, 1.0)


def check_kumaraswamy() -> dict[str, float]:
    """Largest differences of :func:`kumaraswamy` from BoTorch's ``Warp`` (bounds [0, 1], eval mode)
    at 20 random points, and of its and :func:`input_gradient`'s derivatives from central differences."""
    from botorch.models.transforms.input import Warp

    rng, step = np.random.default_rng(1), 1e-6
    x, (a, b) = rng.random(20), (1.7, 0.6)
    warp = Warp(d=1, indices=[0], eps=KUMARASWAMY_EPS, bounds=torch.tensor([[0.0], [1.0]])).double().eval()
    with torch.no_grad():
        warp.concentration1.fill_(a)
        warp.concentration0.fill_(b)
        reference = warp(torch.from_numpy(x[:, None]))[:, 0].numpy()
    w, d_a, d_b = kumaraswamy(x, a, b)
    fd_a = (kumaraswamy(x, a + step, b)[0] - kumaraswamy(x, a - step, b)[0]) / (2 * step)
    fd_b = (kumaraswamy(x, a, b + step)[0] - kumaraswamy(x, a, b - step)[0]) / (2 * step)
    u, zs = rng.random((15, 3)), gp_module.standardize(rng.standard_normal(15))[0]
    theta = np.array([0.1, 0.02, 1.2, 0.3, 0.6, 0.9])
    g = input_gradient(theta, u, zs, 0)
    fd_u = []
    for i in range(u.shape[0]):
        up, down = u.copy(), u.copy()
        up[i, 0] += step
        down[i, 0] -= step
        fd_u.append(
            (gp_module.map_loss(theta, up, zs)[0] - gp_module.map_loss(theta, down, zs)[0]) / (2 * step)
        )
    return {
        "warp_vs_botorch": float(np.abs(reference - w).max()),
        "inverse_round_trip": float(np.abs(kumaraswamy_inverse(w, a, b) - x).max()),
        "concentration_gradients_vs_differences": float(
            max(np.abs(fd_a - d_a).max(), np.abs(fd_b - d_b).max())
        ),
        "input_gradient_vs_differences": float(np.abs(np.array(fd_u) - g).max()),
    }


def input_gradient(theta: np.ndarray, t: np.ndarray, zs: np.ndarray, d: int) -> np.ndarray:
    """``d map_loss / d t_id`` (n,) of ``map_loss(theta, t, zs)`` in input coordinate ``d``:
    ``-(1/n) sum_j W_ij dK_ij/dt_id`` with ``W = alpha alpha^T - K^-1`` and ``dK_ij/dt_id = -s_f
    slope_ij (t_id - t_jd) / l_d^2`` (both triangles of ``K`` hold ``t_i``, ``1/2`` cancels)."""
    n = t.shape[0]
    c, noise, outputscale, lengthscale = theta[0], theta[1], theta[2], theta[3:]
    factor = gp_module.KernelFactor.of(t, noise, outputscale, lengthscale)
    alpha = dpotrs(factor.chol, zs - c, lower=1)[0]
    k_inv = dpotri(factor.chol, lower=1)[0]
    k_inv = np.tril(k_inv) + np.tril(k_inv, -1).T
    slope = np.triu(factor.slope) + np.triu(factor.slope, 1).T
    w = np.outer(alpha, alpha) - k_inv
    diff = t[:, d][:, None] - t[:, d][None, :]
    return outputscale / lengthscale[d] ** 2 * (w * slope * diff).sum(1) / n


def use_kumaraswamy(opt) -> None:  # type: ignore[no-untyped-def]
    """The objectives' models on ``kp`` warped by a learned, shared Kumaraswamy CDF (module docstring)."""
    dim, state = opt.models[0].dim, {}
    floors = gp_module._floors(dim)
    plain_point = opt._model_point
    mu, sigma = KUMARASWAMY_PRIOR

    def fit(n: int) -> tuple[list[np.ndarray], float, float]:
        data = [m._training_data(n) for m in opt.models]
        u = data[0][0].numpy()
        zs = [gp_module.standardize(z.numpy())[0] for _, z in data]
        if not state:
            start = [m._hyperparameters(n, *d_).vector() for m, d_ in zip(opt.models, data, strict=True)]
            state.update(
                phi=np.concatenate([np.concatenate([v[:1], np.log(v[1:])]) for v in start] + [[0.0, 0.0]])
            )
        k = dim + 3

        def loss(phi: np.ndarray) -> tuple[float, np.ndarray]:
            la, lb = phi[-2], phi[-1]
            t = u.copy()
            t[:, 0], dt_da, dt_db = kumaraswamy(u[:, 0], math.exp(la), math.exp(lb))
            total, grad = 0.0, np.zeros_like(phi)
            for m in range(2):
                part = phi[m * k : (m + 1) * k]
                theta = np.maximum(np.concatenate([part[:1], np.exp(part[1:])]), floors)
                try:
                    value, g = gp_module.map_loss(theta, t, zs[m])
                    g_t = input_gradient(theta, t, zs[m], 0)
                except np.linalg.LinAlgError:
                    return math.inf, np.zeros_like(phi)
                g[1:] *= theta[1:]
                total += value
                grad[m * k : (m + 1) * k] = g
                grad[-2] += float(g_t @ dt_da) * math.exp(la)
                grad[-1] += float(g_t @ dt_db) * math.exp(lb)
            for i, lx in ((-2, la), (-1, lb)):  # -log LogNormal(x; mu, sigma) / n in log x
                total += (lx + 0.5 * ((lx - mu) / sigma) ** 2) / n
                grad[i] += (1.0 + (lx - mu) / sigma**2) / n
            return total, grad

        lower = np.concatenate(
            [np.concatenate([[-math.inf], np.log(floors[1:])])] * 2 + [[KUMARASWAMY_RANGE[0]] * 2]
        )
        upper = np.concatenate([np.full(2 * k, math.inf), [KUMARASWAMY_RANGE[1]] * 2])
        found = minimize_box(loss, state["phi"], lower, upper, maxiter=KUMARASWAMY_MAXITER)
        if np.isfinite(found.fun):
            state["phi"] = found.x
        phi = state["phi"]
        thetas = [
            np.maximum(np.concatenate([phi[m * k : m * k + 1], np.exp(phi[m * k + 1 : (m + 1) * k])]), floors)
            for m in range(2)
        ]
        return thetas, math.exp(phi[-2]), math.exp(phi[-1])

    def posteriors(n=None):  # type: ignore[no-untyped-def]
        n = len(opt.models[0].y) if n is None else n
        thetas, a, b = fit(n)
        state["ab"] = (a, b)
        out = []
        for m, theta in zip(opt.models, thetas, strict=True):
            u, z = m._training_data(n)
            t = u.numpy().copy()
            t[:, 0] = kumaraswamy(t[:, 0], a, b)[0]
            out.append(ExactPosterior(torch.from_numpy(t), z, gp_module.Hyperparameters.from_vector(theta)))
        return out

    def model_point(n: int) -> np.ndarray:
        t = plain_point(n)
        u = t.copy()
        u[0] = kumaraswamy_inverse(np.array([t[0]]), *state["ab"])[0]
        return u

    opt.posteriors = posteriors
    opt._model_point = model_point


# ----------------------------------------------------------------------------- kernels


def patch_kernel(name: str) -> None:
    """Every model's kernel ``name`` (``matern32``, ``rbf``): ``pamarm.learning.gp``'s compiled
    kernel matrix and cross-kernel replaced by the same loops on ``(corr, slope)`` of that kernel,
    ``slope = -(d corr / d r) / r`` (Matérn-3/2: ``3 exp(-sqrt(3) r)``; RBF: ``exp(-r^2 / 2)``)."""
    sqrt3 = math.sqrt(3.0)
    if name == "matern32":

        @njit(error_model="numpy")
        def at(r2: float) -> tuple[float, float]:
            s3r = sqrt3 * math.sqrt(max(r2, 1e-30))
            decay = math.exp(-s3r)
            return (1.0 + s3r) * decay, 3.0 * decay

    elif name == "rbf":

        @njit(error_model="numpy")
        def at(r2: float) -> tuple[float, float]:
            e = math.exp(-0.5 * max(r2, 0.0))
            return e, e

    else:
        raise ValueError(name)

    @njit(error_model="numpy")
    def matrices(u, lengthscale, with_slope):  # type: ignore[no-untyped-def]
        n, dim = u.shape
        inv_l2 = 1.0 / np.square(lengthscale)
        corr = np.zeros((n, n))
        slope = np.zeros((n, n) if with_slope else (0, 0))
        for i in range(n):
            for j in range(i, n):
                r2 = 0.0
                for d in range(dim):
                    diff = u[i, d] - u[j, d]
                    r2 += inv_l2[d] * diff * diff
                c, g = at(r2)
                corr[i, j] = c
                if with_slope:
                    slope[i, j] = g
        return corr, slope

    @njit(error_model="numpy")
    def cross(u, center, lengthscale, scaled_t, scaled_sq, outputscale, with_slope):  # type: ignore[no-untyped-def]
        b, dim = u.shape
        n = scaled_t.shape[1]
        k = np.empty((b, n))
        g = np.empty((b, n) if with_slope else (0, 0))
        for p in range(b):
            a_sq = 0.0
            dot = np.zeros(n)
            for d in range(dim):
                a_pd = (u[p, d] - center[d]) / lengthscale[d]
                a_sq += a_pd * a_pd
                for j in range(n):
                    dot[j] += a_pd * scaled_t[d, j]
            for j in range(n):
                c, s = at(a_sq + scaled_sq[j] - 2.0 * dot[j])
                k[p, j] = outputscale * c
                if with_slope:
                    g[p, j] = outputscale * s
        return k, g

    gp_module.matern52_matrices = matrices
    gp_module.matern52_cross = cross


# ----------------------------------------------------------------------------- trend


class TrendPosterior(ExactPosterior):
    """:class:`~pamarm.learning.gp.ExactPosterior` of the residuals ``z - H b`` plus the linear
    mean ``H(u) b``, ``H(u) = [1, u - 1/2]``: the mean and its gradient move by the trend, the
    covariances are the residual GP's. ``train_z`` is the full warped targets (the front's picks)."""

    def __init__(self, train_u, train_z, residual, hyperparameters, beta) -> None:  # type: ignore[no-untyped-def]
        super().__init__(train_u, residual, hyperparameters)
        self.train_z, self.beta = train_z, beta

    def _cross(self, u, with_slope):  # type: ignore[no-untyped-def]
        mean, variance, g, v, k = super()._cross(u, with_slope)
        return mean + self.beta[0] + (u - 0.5) @ self.beta[1:], variance, g, v, k

    def moments_and_cross(self, u, with_gradient):  # type: ignore[no-untyped-def]
        mean, variance, d_mean, d_variance, k, g = super().moments_and_cross(u, with_gradient)
        if d_mean is not None:
            d_mean = d_mean + self.beta[1:]
        return mean, variance, d_mean, d_variance, k, g


def trend_of(u: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``b`` (D + 1,) of the warped targets ``z`` (n,) on ``[1, u - 1/2]`` (n, D + 1): ridge on the
    standardized ``z`` (:data:`TREND_RIDGE` on the slopes, the intercept free), in ``z``'s units."""
    mean, std = z.mean(), z.std() if z.std() > 0 else 1.0
    h = np.concatenate([np.ones((u.shape[0], 1)), u - 0.5], axis=1)
    penalty = TREND_RIDGE * np.eye(h.shape[1])
    penalty[0, 0] = 0.0
    beta = np.linalg.solve(h.T @ h + penalty, h.T @ ((z - mean) / std)) * std
    beta[0] += mean
    return beta


def use_trend(opt) -> None:  # type: ignore[no-untyped-def]
    """The objectives' models with :class:`TrendPosterior`'s linear mean (fits on the residuals)."""
    for model in opt.models:
        plain = model._training_data

        def residual_data(n: int, plain=plain):  # type: ignore[no-untyped-def]
            u, z = plain(n)
            beta = trend_of(u.numpy(), z.numpy()[:, 0])
            h = np.concatenate([np.ones((n, 1)), u.numpy() - 0.5], axis=1)
            return u, z - torch.from_numpy(h @ beta).unsqueeze(-1)

        def posterior(n=None, model=model, plain=plain):  # type: ignore[no-untyped-def]
            n = len(model._y) if n is None else n
            u, z = plain(n)
            beta = trend_of(u.numpy(), z.numpy()[:, 0])
            _, residual = model._training_data(n)
            return TrendPosterior(u, z, residual, model._hyperparameters(n, u, residual), beta)

        model._training_data = residual_data
        model.posterior = posterior


# ----------------------------------------------------------------------------- ICM's samples

COUPLING = {"rho": 0.0}
"""The correlation :func:`coupled_sobol_normal` mixes the base samples with (set per ask)."""


def coupled_sobol_normal(plain):  # type: ignore[no-untyped-def]
    """``acquisition.sobol_normal`` with its two objectives' samples correlated by ``COUPLING``."""

    def draw(n_samples: int, shape: tuple[int, ...], seed: int) -> np.ndarray:
        w = plain(n_samples, shape, seed)
        rho = COUPLING["rho"]
        if shape[-1] != 2 or rho == 0.0:
            return w
        w = w.copy()
        w[..., 1] = rho * w[..., 0] + math.sqrt(1.0 - rho * rho) * w[..., 1]
        return w

    return draw


def output_correlation(posteriors: list[ExactPosterior]) -> float:
    """``rho`` of the two models' whitened residuals ``e_m = L_m^T alpha_m`` (module docstring)."""
    e = [p._chol_np.T @ p._alpha_np for p in posteriors]
    return float(e[0] @ e[1] / math.sqrt((e[0] @ e[0]) * (e[1] @ e[1])))


def use_icm(opt) -> None:  # type: ignore[no-untyped-def]
    """qLogNEHVI's samples coupled by :func:`output_correlation` (``acq_module.sobol_normal``
    patched once, by :func:`main`)."""
    plain = opt._model_point

    def model_point(n: int) -> np.ndarray:
        COUPLING["rho"] = output_correlation(opt.posteriors(n))
        try:
            return plain(n)
        finally:
            COUPLING["rho"] = 0.0

    opt._model_point = model_point


# ----------------------------------------------------------------------------- local ends


def use_local_ends(opt, k: int) -> None:  # type: ignore[no-untyped-def]
    """The last ``k`` trials on the ends by LogEI on local models (module docstring)."""
    plain = opt.ask
    budget = r4.BUDGET

    def ask() -> np.ndarray:
        n = len(opt.models[0].y)
        if n < budget - k:
            return plain()
        objective = opt.models[(n - (budget - k)) % 2]
        y, x = objective.y, objective.X
        best = x[int(np.nanargmin(y))]
        lo, hi = opt.bounds[:, 0], opt.bounds[:, 1]
        half = 0.5 * LOCAL_SIDE * (hi - lo)
        box = np.stack([np.maximum(best - half, lo), np.minimum(best + half, hi)], 1)
        inside = ((x >= box[:, 0]) & (x <= box[:, 1])).all(axis=1)
        if inside.sum() < LOCAL_MIN_TRIALS:
            return objective.ask()
        settings = dataclasses.replace(objective.settings, n_initial=int(inside.sum()))
        local = BayesianOptimizer(box, objective.seed, settings=settings)
        for xi, yi in zip(x[inside], y[inside], strict=True):
            local.tell(xi, None if np.isnan(yi) else float(yi), failed=bool(np.isnan(yi)))
        return local.ask()

    opt.ask = ask


# ----------------------------------------------------------------------------- variants


def make(variant: str, s: bench.Setting, dof: int, seed: int):  # type: ignore[no-untyped-def]
    """``(optimizer, first changed trial)`` of ``variant`` (module docstring); ``A+B`` composes
    variants (``logkpC`` first: the others act on the optimizer inside its warped coordinates)."""
    parts = variant.split("+")
    gain = [p for p in parts if p.startswith("logkp")]
    if gain:
        shell = warped_gain_optimizer(s, dof, seed, float(gain[0][5:]))
        outer, opt = shell, shell.opt
    else:
        outer = opt = bench.make_method("qlognehvi", s, dof, seed, r4.BUDGET)
    start = opt.settings.n_initial
    for part in parts:
        if part.startswith("local"):
            use_local_ends(opt, int(part[5:]))
            start = start if len(parts) > 1 else r4.BUDGET - int(part[5:])
        elif part in ("logloss", "logloss-all", "lognocap"):
            use_log_loss(opt, cap=part != "lognocap", exploitation=part == "logloss-all")
        elif part == "trend":
            use_trend(opt)
        elif part == "boxcox":
            use_box_cox(opt)
        elif part == "icm":
            use_icm(opt)
        elif part == "kwarp":
            use_kumaraswamy(opt)
        elif not part.startswith("logkp") and part not in ("matern32", "rbf"):
            raise ValueError(f"unknown variant {part!r}")
    return outer, start


DESCRIPTIONS = {
    "shipped": (
        "the shipped search (v0.6.0) rerun from its cached first 36 trials (bit-identical jobs): "
        "the paired baseline"
    ),
    "logloss": (
        "objectives' models on log(min(y, y_min + 3 delta)) (the log of the loss, the shipped cap), "
        "trials 14-59"
    ),
    "logloss-all": "logloss for the exploitation's weighted-sum model too",
    "lognocap": "objectives' models on log(y): BoTorch's Log then Standardize outcome chain, no cap",
    "boxcox": (
        "objectives' models on the Box-Cox transform of y, lambda by maximum likelihood in [-1, 1] "
        "at every ask"
    ),
    "logkp3": "every model sees kp on the axis log(1 + 3 u) / log(4) (u its unit coordinate)",
    "logkp10": "every model sees kp on the axis log(1 + 10 u) / log(11)",
    "logkp30": "every model sees kp on the axis log(1 + 30 u) / log(31)",
    "lognocap+logkp10": "lognocap and logkp10 together",
    "lognocap+logkp30": "lognocap and logkp30 together",
    "kwarp": (
        "objectives' models see kp through a learned Kumaraswamy CDF (BoTorch's Warp), shared by both, "
        "fitted with their hyperparameters by MAP at every ask"
    ),
    "matern32": "every model's kernel Matern-3/2 (shipped 5/2; same priors and floors)",
    "rbf": "every model's kernel the squared exponential",
    "trend": (
        "objectives' models with a linear mean (ridge plug-in, penalty 1 on the slopes), the GP on "
        "the residuals"
    ),
    "icm": (
        "qLogNEHVI's joint samples coupled by an ICM's output correlation (of the models' whitened residuals)"
    ),
    "local4": (
        "the last 4 exploitation trials on the ends (L_pos, L_vel in turn) by LogEI on local models "
        "(box of side 0.5 around the objective's best trial)"
    ),
    "local8": "the last 8 the same way",
}
"""The round's variants, as ``--collect`` describes them."""


def end_gains(points: np.ndarray, rows: np.ndarray, bounds: np.ndarray) -> tuple[float, float]:
    """``kp`` (fraction of its range) of the trials at the front's ends (least ``L_pos``, ``L_vel``)
    of ``points`` (n, 7), ``rows`` (n, 2)."""
    kp = (points[:, 0] - bounds[0, 0]) / (bounds[0, 1] - bounds[0, 0])
    masked = np.where(np.isfinite(rows).all(axis=1)[:, None], rows, np.inf)
    return float(kp[np.argmin(masked[:, 0])]), float(kp[np.argmin(masked[:, 1])])


def check_kernel(name: str) -> dict[str, float]:
    """Largest differences of :func:`patch_kernel`'s posterior (20 random points in 3 dimensions,
    fixed hyperparameters) from BoTorch's model with GPyTorch's kernel ``name``, and of the posterior
    mean's and the MAP loss's gradients from central differences (step 1e-6)."""
    from gpytorch.kernels import MaternKernel, RBFKernel

    patch_kernel(name)
    rng = np.random.default_rng(0)
    u, z, x = rng.random((20, 3)), rng.standard_normal(20), rng.random((4, 3))
    hp = gp_module.Hyperparameters(0.1, 0.01, 1.3, np.array([0.3, 0.5, 0.8]))
    post = ExactPosterior(torch.from_numpy(u), torch.from_numpy(z)[:, None], hp)
    mean, variance, d_mean, _ = post.mean_and_variance_with_gradient(x)
    step, eye = 1e-6, np.eye(3)
    fd_mean = np.stack(
        [
            (post.mean_and_variance(x + step * eye[d])[0] - post.mean_and_variance(x - step * eye[d])[0])
            / (2 * step)
            for d in range(3)
        ],
        axis=1,
    )
    theta, zs = hp.vector(), gp_module.standardize(z)[0]
    loss_grad = gp_module.map_loss(theta, u, zs)[1]
    steps = step * np.eye(theta.size)
    fd_loss = [
        (gp_module.map_loss(theta + e, u, zs)[0] - gp_module.map_loss(theta - e, u, zs)[0]) / (2 * step)
        for e in steps
    ]
    model = post.model()
    kernel = MaternKernel(nu=1.5, ard_num_dims=3) if name == "matern32" else RBFKernel(ard_num_dims=3)
    kernel.lengthscale = torch.tensor(hp.lengthscale)
    model.covar_module.base_kernel = kernel.double()
    with torch.no_grad():
        reference = model.posterior(torch.from_numpy(x))
    return {
        "mean_vs_botorch": float(np.abs(reference.mean.numpy()[:, 0] - mean).max()),
        "variance_vs_botorch": float(np.abs(reference.variance.numpy()[:, 0] - variance).max()),
        "mean_gradient_vs_differences": float(np.abs(fd_mean - d_mean).max()),
        "map_loss_gradient_vs_differences": float(np.abs(np.array(fd_loss) - loss_grad).max()),
    }


def warp_fit(s: bench.Setting, out: Path, dofs: tuple[int, ...] = (3, 0), n: int = 36) -> dict:  # type: ignore[type-arg]
    """Where ``kwarp``'s fitted warp puts ``kp`` = 0.1, 0.2, 0.5 of its range after ``n`` trials: its
    jobs' first ``n`` trials told again, the fits chained from trial 14 as the run did (medians,
    min, max over the seeds, per DoF of ``dofs``)."""
    result = {}
    for dof in dofs:
        rows = []
        for seed in r4.SEEDS:
            opt, _ = make("kwarp", s, dof, seed)
            with np.load(out / "jobs" / f"kwarp-dof{dof + 1}-seed{seed}.npz") as cached:
                x, y = cached["x"], cached["y"]
            for k in range(n):
                ok = bool(np.isfinite(y[k]).all())
                opt.tell(x[k], y[k] if ok else None, failed=not ok)
                if k + 1 >= opt.settings.n_initial and k + 1 < n:
                    opt.posteriors(k + 1)
            warped = opt.posteriors(n)[0].train_u.numpy()[:, 0]
            u = to_unit(x[:n], s.bounds(dof))[:, 0]
            order = np.argsort(u)
            rows.append(np.interp([0.1, 0.2, 0.5], u[order], warped[order]))
        values = np.array(rows)
        result[f"DoF{dof + 1}"] = {
            "kp": [0.1, 0.2, 0.5],
            "warped_median": np.round(np.median(values, 0), 3).tolist(),
            "warped_min": np.round(values.min(0), 3).tolist(),
            "warped_max": np.round(values.max(0), 3).tolist(),
        }
    return result


def objective_correlation(jobs: Path, n: int = 36) -> dict[str, dict[str, float]]:
    """Per DoF, the correlation of the two objectives' warped targets over the shipped jobs' first
    ``n`` trials (the qLogNEHVI phase's data), median / min / max over the seeds."""
    result = {}
    for dof in range(4):
        values = []
        for seed in r4.SEEDS:
            with np.load(jobs / f"qlognehvi-dof{dof + 1}-seed{seed}-n{r4.BUDGET}.npz") as cached:
                y = cached["y"][:n]
            z = [gp_module.warp_targets(impute_failed(y[:, m])) for m in range(2)]
            values.append(float(np.corrcoef(z[0], z[1])[0, 1]))
        result[f"DoF{dof + 1}"] = {
            "median": round(float(np.median(values)), 3),
            "min": round(min(values), 3),
            "max": round(max(values), 3),
        }
    return result


def collect(out: Path, path: Path, jobs: Path) -> None:
    """``levers_round5.json``: every variant of :data:`DESCRIPTIONS` run into ``out``, with the
    per-seed differences of its ratios from ``shipped``'s (``d_hv``, ``d_rmse``) and the ``kp`` of
    its ends' trials (``p_end_kp``, ``v_end_kp``; Algorithm 1's 200 from ``jobs``)."""
    base = json.loads((out / "shipped.json").read_text())["per_dof"]
    lower, upper = load_control_config().bounds.arrays()
    ends = {}
    for name, folder, suffix in [("alg1", jobs, "-n200")] + [(v, out / "jobs", "") for v in DESCRIPTIONS]:
        for dof in range(4):
            for seed in r4.SEEDS:
                prefix = "alg1" if name == "alg1" else name
                file = folder / f"{prefix}-dof{dof + 1}-seed{seed}{suffix}.npz"
                if file.exists():
                    with np.load(file) as cached:
                        bounds = np.stack([lower[dof], upper[dof]], 1)
                        ends[name, dof, seed] = end_gains(cached["x"], cached["y"], bounds)
    rows = []
    for variant, description in DESCRIPTIONS.items():
        if not (out / f"{variant}.json").exists():
            continue
        result = json.loads((out / f"{variant}.json").read_text())
        for dof, rec in result["per_dof"].items():
            for key in ("hv", "rmse"):
                diff = np.array(rec[key]) - np.array(base[dof][key])
                rec[f"d_{key}_per_seed"] = [round(float(v), 4) for v in diff]
                rec[f"d_{key}_median"] = round(float(np.median(diff)), 4)
                rec[f"{key}_better_seeds"] = int((diff > 0).sum() if key == "hv" else (diff < 0).sum())
            d = int(dof[3:]) - 1
            for k, end in enumerate(("p_end_kp", "v_end_kp")):
                for who, prefix in ((variant, ""), ("alg1", "alg1_")):
                    values = [ends[who, d, seed][k] for seed in r4.SEEDS]
                    rec[f"{prefix}{end}"] = [round(v, 3) for v in values]
                    rec[f"{prefix}{end}_median"] = round(float(np.median(values)), 3)
        rows.append({"variant": variant, "description": description, **result})
    note = (
        "round 5 (issue 36): model levers; medians of per-seed ratios against the cached Algorithm 1 "
        "jobs (200 rollouts) of the same seeds; per (DoF, seed) one 60-rollout qLogNEHVI run from "
        "the shipped run's cached first 14 trials (36 for local*); hv: HV 60 / Alg. 1 200, rmse: "
        "theta_opt's RMSE 60 / Alg. 1 200, p_end, v_end: least L_pos / r_pos, L_vel / r_vel; d_*: "
        "paired per-seed differences from shipped; p_end_kp, v_end_kp: kp (fraction of its range) "
        "of the trials at those ends; docs/results/mobo/screen_round5.py"
    )
    record = {
        "note": note,
        "objective_correlation_first36": objective_correlation(jobs),
        "checks": json.loads((out / "kernel_checks.json").read_text()),
        "kwarp_fit_after_36": json.loads((out / "kwarp_fit.json").read_text()),
        "variants": rows,
    }
    path.write_text(json.dumps(record, indent=1) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=Path, required=True, help="the shipped run's OUT/jobs")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--collect", type=Path, help="write the round's JSON from OUT and stop")
    parser.add_argument(
        "--check", choices=("matern32", "rbf", "kwarp"), help="check a patched kernel or the warp and stop"
    )
    parser.add_argument("--warp-fit", action="store_true", help="where kwarp's fits put kp, then stop")
    parser.add_argument("variants", nargs="*")
    args = parser.parse_args()
    if args.check is not None:
        path = args.out / "kernel_checks.json"
        checks = json.loads(path.read_text()) if path.exists() else {}
        checks[args.check] = check_kumaraswamy() if args.check == "kwarp" else check_kernel(args.check)
        path.write_text(json.dumps(checks))
        print(args.check, checks[args.check])
        return
    if args.collect is not None:
        collect(args.out, args.collect, args.jobs)
        return
    s = r4.setting()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.warp_fit:
        fitted = warp_fit(s, args.out)
        (args.out / "kwarp_fit.json").write_text(json.dumps(fitted))
        print(fitted)
        return
    acq_module.sobol_normal = coupled_sobol_normal(acq_module.sobol_normal)
    for variant in args.variants:
        for kernel in {"matern32", "rbf"} & set(variant.split("+")):
            patch_kernel(kernel)
        r4.screen(variant, s, args.jobs, args.out, None if variant in r4.PATTERNS else make)


if __name__ == "__main__":
    main()
