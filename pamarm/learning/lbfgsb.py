"""Bounded L-BFGS-B without :func:`scipy.optimize.minimize`'s per-call and per-evaluation wrapping.

:func:`minimize_box` drives SciPy's compiled L-BFGS-B step (``scipy.optimize._lbfgsb.setulb``, the
routine ``minimize(method="L-BFGS-B")`` calls, SciPy >= 1.15) with the same defaults and stopping
rules, so it returns the same iterates bit for bit (``tests/test_bo.py``). What it leaves out is
``minimize``'s ``ScalarFunction`` bookkeeping (argument copies, memoization, counters, bound
conversion) and its result object: about 0.3 ms per evaluation and 1-3 ms per call, which were half
of a proposal's acquisition time on 6 x 7 variables (:mod:`pamarm.learning.acquisition`) and the
setup of every warm hyperparameter fit (:mod:`pamarm.learning.gp`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import _lbfgsb

MAXCOR = 10
"""Stored correction pairs (SciPy's ``maxcor`` default)."""

FTOL = 1e7 * np.finfo(float).eps
"""Relative reduction of the objective that stops the iteration (SciPy's ``ftol`` default, 2.2e-9)."""

GTOL = 1e-5
"""Projected-gradient infinity norm that stops the iteration (SciPy's ``gtol`` default)."""

MAXITER = 15000
"""Iterations after which the iteration stops (SciPy's ``maxiter`` default)."""

MAXFUN = 15000
"""Evaluations after which the iteration stops at the next iterate (SciPy's ``maxfun`` default)."""

MAXLS = 20
"""Line-search steps per iteration (SciPy's ``maxls`` default)."""

_NEW_X, _FG, _CONVERGENCE, _STOP = 1, 3, 4, 5
"""``task[0]`` codes of ``setulb``: new iterate, evaluate f and g, converged, stop requested."""


@dataclass(frozen=True, eq=False)  # holds an array
class BoxResult:
    """The end of :func:`minimize_box`: point ``x`` (n,), value ``fun``, iterations, evaluations.

    ``converged`` is True when the relative-reduction or projected-gradient test stopped it (not
    ``maxiter``/``maxfun``, and not an abnormal line search).
    """

    x: np.ndarray
    fun: float
    nit: int
    nfev: int
    converged: bool


def minimize_box(
    fun_and_grad: Callable[[np.ndarray], tuple[float, np.ndarray]],
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    maxiter: int = MAXITER,
) -> BoxResult:
    """Minimize ``f`` over the box ``lower <= x <= upper`` (n,) from ``x0`` (n,) by L-BFGS-B.

    ``fun_and_grad(x)`` returns ``(f(x), grad f(x) (n,))``; it is given a fresh copy of ``x``. Bounds
    may be ``inf`` on either side. ``x0`` is clipped into the box. Same iterates and result as
    ``scipy.optimize.minimize(fun_and_grad, x0, jac=True, method="L-BFGS-B", bounds=...,
    options={"maxiter": maxiter})``.
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    x = np.clip(np.asarray(x0, dtype=np.float64).ravel(), lower, upper)
    n = x.size
    finite_lower, finite_upper = np.isfinite(lower), np.isfinite(upper)
    # nbd: 0 unbounded, 1 lower only, 2 both, 3 upper only
    nbd = np.where(finite_lower, np.where(finite_upper, 2, 1), np.where(finite_upper, 3, 0)).astype(np.int32)
    low = np.where(finite_lower, lower, 0.0)
    up = np.where(finite_upper, upper, 0.0)
    f = 0.0
    g = np.zeros(n)
    m = MAXCOR
    wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m)
    iwa = np.zeros(3 * n, dtype=np.int32)
    task = np.zeros(2, dtype=np.int32)
    ln_task = np.zeros(2, dtype=np.int32)
    lsave = np.zeros(4, dtype=np.int32)
    isave = np.zeros(44, dtype=np.int32)
    dsave = np.zeros(29)
    factr = FTOL / np.finfo(float).eps
    nit = nfev = 0
    while True:
        _lbfgsb.setulb(
            m, x, low, up, nbd, f, g, factr, GTOL, wa, iwa, task, lsave, isave, dsave, MAXLS, ln_task
        )
        if task[0] == _FG:
            value, grad = fun_and_grad(x.copy())
            f = float(value)
            g = np.array(grad, dtype=np.float64)
            nfev += 1
        elif task[0] == _NEW_X:
            nit += 1
            if nit >= maxiter or nfev > MAXFUN:
                task[0], task[1] = _STOP, 504
        else:
            break
    return BoxResult(x, f, nit, nfev, bool(task[0] == _CONVERGENCE))
