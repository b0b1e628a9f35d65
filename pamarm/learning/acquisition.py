"""Acquisition function and its optimization on the unit cube (paper section ``ssec:bo``).

* :func:`log_expected_improvement`: the paper's expected improvement, computed in log space, on a
  BoTorch model (the reference), and :class:`PosteriorLogEI`, the same function on an
  :class:`~pamarm.learning.gp.ExactPosterior` (what the optimizer maximizes: identical values,
  a fraction of the cost, see :mod:`pamarm.learning.gp`).
* :func:`initial_conditions`: deterministic, cheap start points for the acquisition optimizer.
* :func:`optimize_acquisition`: multi-start L-BFGS-B from those start points.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import torch
from botorch.acquisition import LogExpectedImprovement
from botorch.acquisition.analytic import _log_ei_helper, _scaled_improvement
from botorch.exceptions.warnings import OptimizationWarning
from botorch.generation.gen import gen_candidates_scipy
from botorch.models.model import Model
from torch.quasirandom import SobolEngine

from pamarm.learning.gp import ExactPosterior

Acquisition = Callable[[torch.Tensor], torch.Tensor]
"""An acquisition function: points (b, 1, D) -> values (b,), differentiable (as BoTorch's)."""

MIN_ACQUISITION_VARIANCE = 1e-12
"""Variance floor of BoTorch's analytic acquisition functions (``_mean_and_sigma``'s ``min_var``)."""

PERTURBATION_SCALES = (0.01, 0.05, 0.2)
"""Standard deviations (unit-cube units) of the Gaussian perturbations of the best points."""


def log_expected_improvement(model: Model, best_z: float) -> LogExpectedImprovement:
    """``alpha(u) = log E[max(0, z* - f(u))]`` for minimization, ``z* = best_z`` the incumbent.

    With ``f(u) ~ N(mu, s^2)`` and ``t = (z* - mu) / s``, ``EI = s * (t Phi(t) + phi(t))``.
    LogEI has the same maximiser as EI (log is monotone) but BoTorch evaluates it with an
    asymptotically exact ``log h(t)`` (Ament et al., 2023): far from the incumbent (``t << 0``) EI
    and its gradient underflow to exactly 0 in float64 (``phi(t) ~ exp(-t^2/2)``), leaving the
    gradient-based optimizer flat plateaus, while LogEI stays finite with informative gradients.
    """
    return LogExpectedImprovement(model, best_f=torch.tensor(best_z, dtype=torch.float64), maximize=False)


class PosteriorLogEI:
    """:func:`log_expected_improvement` evaluated on ``posterior``: ``log(s h(t))``, ``t = (z* - mu) / s``.

    BoTorch's own LogEI arithmetic (``_scaled_improvement``, ``_log_ei_helper``) on the mean and
    standard deviation of an :class:`~pamarm.learning.gp.ExactPosterior`; called on points (b, 1, D),
    returns (b,), differentiable.
    """

    def __init__(self, posterior: ExactPosterior, best_z: float) -> None:
        self.posterior = posterior
        self.best_z = torch.tensor(best_z, dtype=torch.float64)

    def __call__(self, u: torch.Tensor) -> torch.Tensor:
        mean, variance = self.posterior.mean_and_variance(u.squeeze(-2))
        sigma = variance.clamp_min(MIN_ACQUISITION_VARIANCE).sqrt()
        return _log_ei_helper(_scaled_improvement(mean, sigma, self.best_z, maximize=False)) + sigma.log()


def initial_conditions(
    acqf: Acquisition,
    best_u: torch.Tensor,
    *,
    n_raw: int,
    n_local: int,
    n_restarts: int,
    seed: int,
) -> torch.Tensor:
    """Start points (n_restarts, 1, D) for :func:`optimize_acquisition`, a pure function of ``seed``.

    Two candidate pools are scored with ``acqf`` in one batch: ``n_raw`` scrambled-Sobol points of
    the unit cube (global), and the best observed points ``best_u`` (k, D) plus ``n_local``
    Gaussian perturbations of them, spread evenly over them and over :data:`PERTURBATION_SCALES`
    and clipped to the cube (local). The ``ceil(n_restarts / 2)`` best global candidates and the
    best local ones fill the starts, so that at least one start explores and one refines.
    """
    dim = best_u.shape[-1]
    opts = {"dtype": best_u.dtype, "device": best_u.device}
    global_pool = SobolEngine(dim, scramble=True, seed=seed).draw(n_raw, dtype=best_u.dtype).to(best_u.device)
    gen = torch.Generator(device=best_u.device).manual_seed(seed)
    centers = best_u.repeat_interleave(math.ceil(n_local / best_u.shape[0]), dim=0)[:n_local]
    scales = torch.tensor(PERTURBATION_SCALES, **opts).repeat(math.ceil(n_local / len(PERTURBATION_SCALES)))
    noise = torch.randn(n_local, dim, generator=gen, **opts) * scales[:n_local, None]
    pool = torch.cat([global_pool, best_u, (centers + noise).clamp(0.0, 1.0)])
    with torch.no_grad():
        values = acqf(pool.unsqueeze(-2))
    n_global = min(math.ceil(n_restarts / 2), n_raw)
    n_local_starts = min(n_restarts - n_global, pool.shape[0] - n_raw)
    picks = [
        torch.topk(values[:n_raw], n_global).indices,
        n_raw + torch.topk(values[n_raw:], n_local_starts).indices,
    ]
    return pool[torch.cat(picks)].unsqueeze(-2)


def optimize_acquisition(
    acqf: Acquisition, starts: torch.Tensor, *, maxiter: int
) -> tuple[torch.Tensor, float]:
    """Maximize ``acqf`` over the unit cube from ``starts`` (b, 1, D) by L-BFGS-B (``maxiter`` each).

    Each start is its own bounded L-BFGS-B problem (BoTorch's batched mode). Returns the best
    point (D,) and its acquisition value. A start whose line search stops early (scipy's
    "ABNORMAL" status, an ``OptimizationWarning``) still yields a valid, improved point, so that
    warning is silenced; the best start is kept either way.
    """
    with warnings.catch_warnings(record=True) as caught:  # BoTorch forces "always" on its warnings
        cands, values = gen_candidates_scipy(
            starts, acqf, lower_bounds=0.0, upper_bounds=1.0, options={"maxiter": maxiter}
        )
    for w in caught:
        if not issubclass(w.category, OptimizationWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    best = int(torch.argmax(values))
    return cands[best, 0].detach().clamp(0.0, 1.0), float(values[best])
