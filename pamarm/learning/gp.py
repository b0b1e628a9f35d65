"""Gaussian-process surrogate for Bayesian optimization (paper section ``ssec:bo``).

Three small pieces, used by :mod:`pamarm.learning.bo`:

* :func:`to_unit` / :func:`from_unit`: the affine map between the search box and the unit cube,
  ``u = (x - lo) / (hi - lo)``, using the FIXED bounds of the problem (never the data), so that a
  point keeps its coordinates however the data set grows.
* :func:`warp_targets`: a monotone output warp applied before standardization (see its docstring
  for the rule and the benchmark that chose it).
* :func:`build_gp` / :func:`fit_gp`: a BoTorch ``SingleTaskGP`` with constant mean, the paper's
  Matérn-5/2 ARD kernel and learned Gaussian noise, fitted by maximizing the marginal likelihood
  plus log-priors (MAP) with L-BFGS-B.

The model (paper eqs. for ``mu`` and ``sigma^2``) is

    z(u) ~ GP(c, k),   k(a, b) = s_f * (1 + sqrt(5) r + 5/3 r^2) exp(-sqrt(5) r),
    r^2 = sum_d (a_d - b_d)^2 / l_d^2,   z_i = z(u_i) + eps_i,  eps_i ~ N(0, s_n),

on unit-cube inputs ``u`` and standardized warped targets ``z``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import torch
from botorch.exceptions.errors import ModelFittingError
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.models.transforms.outcome import Standardize
from botorch.utils.sampling import manual_seed
from gpytorch.constraints import GreaterThan
from gpytorch.kernels import MaternKernel, ScaleKernel
from gpytorch.likelihoods import GaussianLikelihood
from gpytorch.mlls import ExactMarginalLogLikelihood
from gpytorch.priors import LogNormalPrior
from scipy.special import ndtri
from scipy.stats import rankdata

OutputWarp = Literal["auto", "none", "log", "copula"]
"""Name of an output warp, see :func:`warp_targets`."""

NOISE_FLOOR = 1e-6
"""Lower bound on the noise variance of the standardized targets (keeps the Cholesky stable)."""

LENGTHSCALE_FLOOR = 2.5e-2
"""Lower bound on the unit-cube lengthscales (as BoTorch's default model)."""

Hyperparameters = dict[str, torch.Tensor]
"""Raw (unconstrained) GP hyperparameters by parameter name; used to warm-start a fit."""


def to_unit(x: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Map points ``x`` (..., D) from the box ``bounds`` (D, 2) to the unit cube, clipped to [0, 1]."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    return np.clip((x - lo) / (hi - lo), 0.0, 1.0)


def from_unit(u: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Map unit-cube points ``u`` (..., D) to the box ``bounds`` (D, 2), clipped to the box."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    return np.clip(lo + u * (hi - lo), lo, hi)


def warp_targets(y: np.ndarray, method: OutputWarp = "auto") -> np.ndarray:
    """Monotone (order-preserving) warp of the targets ``y`` (n,) before standardization.

    * ``"log"``: ``z = log(min(y - min(y), 3 delta) + delta)`` with ``delta = median(y) - min(y)``
      (``mean(y) - min(y)`` if that is 0; 1 if all ``y`` are equal). A log of the distance to the
      incumbent, so decades of loss weigh equally, with values worse than ``min(y) + 3 delta``
      capped: an unstable controller's loss of 1e4 is just "bad", it does not stretch the scale
      and flatten the region that matters. Defined for any real ``y`` and invariant to shifting
      and scaling ``y``; ``delta`` keeps the best point from becoming a ``log 0`` outlier and,
      as the data gather near the optimum, shrinks to resolve them.
    * ``"none"``: ``z = y``.
    * ``"copula"``: Gaussian copula of the ranks, ``z_i = Phi^-1((rank_i - 1/2) / n)`` (ties share
      their mean rank); robust to any range but it discards magnitudes.
    * ``"auto"`` (default) = ``"log"``.

    Chosen by ``benchmarks/bo_overhead.py --warps`` (median simple regret over 10 seeds, with
    ``acq_maxiter = 20``): on the robot-like ``unstable7`` (range 1e-2 .. 2e4) ``log`` beats
    ``copula`` about twofold and ``none`` by two orders of magnitude, on Branin and Rosenbrock-4
    it beats ``none`` 80-fold and 160-fold; on Hartmann-6 ``none`` was ahead (2e-4 against 1e-3);
    without the cap ``log`` was ~100x worse on ``unstable7``. All warps are non-decreasing, so
    the incumbent (the minimum) is unchanged.
    """
    y = np.asarray(y, dtype=np.float64)
    if method == "none":
        return y.copy()
    if method in ("auto", "log"):
        gap = y - y.min()
        delta = next((float(d) for d in (np.median(gap), gap.mean()) if d > 0.0), 1.0)
        return np.log(np.minimum(gap, 3.0 * delta) + delta)
    if method == "copula":
        return ndtri((rankdata(y) - 0.5) / y.size)
    raise ValueError(f"unknown output warp {method!r}; expected one of 'auto', 'none', 'log', 'copula'")


def build_gp(train_u: torch.Tensor, train_z: torch.Tensor) -> SingleTaskGP:
    """GP on unit-cube inputs ``train_u`` (n, D) and warped targets ``train_z`` (n, 1), float64.

    Kernel ``ScaleKernel(MaternKernel(nu=2.5, ard_num_dims=D))``; targets standardized by BoTorch's
    ``Standardize`` (posteriors come back on the warped scale). Priors (all weak, on standardized
    targets and unit-cube inputs): lengthscales ``LogNormal(sqrt(2) + log(D)/2, sqrt(3))``, the
    dimension-scaled prior of Hvarfner et al. (2024) that BoTorch uses by default, floored at
    :data:`LENGTHSCALE_FLOOR`; signal variance ``LogNormal(0, 1)``; noise variance
    ``LogNormal(-4, 1)`` floored at :data:`NOISE_FLOOR`. Every hyperparameter starts at its
    prior's mode.
    """
    dim = train_u.shape[-1]
    ls_prior = LogNormalPrior(loc=math.sqrt(2.0) + 0.5 * math.log(dim), scale=math.sqrt(3.0))
    os_prior = LogNormalPrior(loc=0.0, scale=1.0)
    noise_prior = LogNormalPrior(loc=-4.0, scale=1.0)
    kernel = ScaleKernel(
        MaternKernel(
            nu=2.5,
            ard_num_dims=dim,
            lengthscale_prior=ls_prior,
            lengthscale_constraint=GreaterThan(
                LENGTHSCALE_FLOOR, transform=None, initial_value=ls_prior.mode
            ),
        ),
        outputscale_prior=os_prior,
        outputscale_constraint=GreaterThan(1e-4, transform=None, initial_value=os_prior.mode),
    )
    likelihood = GaussianLikelihood(
        noise_prior=noise_prior,
        noise_constraint=GreaterThan(NOISE_FLOOR, transform=None, initial_value=noise_prior.mode),
    )
    return SingleTaskGP(
        train_u, train_z, likelihood=likelihood, covar_module=kernel, outcome_transform=Standardize(m=1)
    )


def hyperparameters(model: SingleTaskGP) -> Hyperparameters:
    """A detached copy of the model's raw hyperparameters (a warm start for :func:`fit_gp`)."""
    return {name: p.detach().clone() for name, p in model.named_parameters()}


def fit_gp(
    model: SingleTaskGP, *, init: Hyperparameters | None = None, maxiter: int | None = None, seed: int = 0
) -> tuple[SingleTaskGP, bool]:
    """Fit ``model`` in place by MAP (marginal likelihood plus log-priors); ``(model in eval mode, ok)``.

    ``init`` warm-starts the raw hyperparameters (else they stay at the prior modes); ``maxiter``
    caps the L-BFGS-B iterations (``None``: run to convergence). Deterministic: BoTorch's retry
    after a failed attempt resamples hyperparameters from the priors, which here draws from a torch
    RNG seeded with ``seed`` and restored afterwards. If every attempt fails (``ok`` False), the
    model keeps the starting hyperparameters rather than raising; the caller reports it.
    """
    if init is not None:
        with torch.no_grad():
            for name, p in model.named_parameters():
                p.copy_(init[name])
    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    options = {} if maxiter is None else {"options": {"maxiter": maxiter}}
    ok = True
    with manual_seed(seed):
        try:
            fit_gpytorch_mll(mll, optimizer_kwargs=options)
        except ModelFittingError:
            ok = False
    return model.eval(), ok
