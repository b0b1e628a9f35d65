"""PID feedback plus feedforward (``eq:compfb``, ``eq:compff``), independent per DoF.

Per-DoF parameters ``θ_i = [kp, kd, ki, kpos, kvel, kacc, p0]`` (``eq:BOpara``; the paper's
``k^P, k^D, k^I`` written lower-case) form an
array ``theta`` of shape (4, 7); the gain matrices are diagonal. The controller's output
``u_raw`` is dimensionless and meant for [-1, 1] (the rollout clips it, the co-contraction
map turns it into pressures); the gains therefore carry the units

    kp: 1/rad,  kd: s/rad,  ki: 1/(rad*s),  kpos: 1/rad,  kvel: s/rad,  kacc: s^2/rad.

``p0`` (normalized co-contraction, [0, 1]) is carried here because it is tuned with the
gains, but only the co-contraction map uses it.

Sign convention. The paper's error is ``q̃ = q - q_des``. With muscle ``2i`` the agonist
(positive ``u`` raises ``q_i``), ``eq:compfb`` is stabilizing for positive gains only with
a minus sign, so this module uses

    u_fb = -(kp q̃ + kd q̃̇ + ki q̃ˢ) = kp e + kd ė + ki ∫e,    e = q_des - q,
    u_ff = kpos q_des + kvel q̇_des + kacc q̈_des,
    u_raw = u_fb + u_ff,

where ``q̃̇ = q̇ - q̇_des`` uses the robot's velocity estimate (no differencing here).
"""

from __future__ import annotations

import numpy as np

from pamarm.robot.interface import N_DOF

THETA_NAMES: tuple[str, ...] = ("kp", "kd", "ki", "kpos", "kvel", "kacc", "p0")
"""Column order of ``theta`` (``eq:BOpara``)."""
N_THETA = len(THETA_NAMES)
KP, KD, KI, KPOS, KVEL, KACC, P0 = range(N_THETA)


def check_theta(theta: np.ndarray) -> np.ndarray:
    """``theta`` as a (4, 7) float array; refuses a wrong shape, non-finite entries, p0 outside [0, 1]."""
    theta = np.array(theta, dtype=float)
    if theta.shape != (N_DOF, N_THETA):
        raise ValueError(
            f"theta must have shape ({N_DOF}, {N_THETA}) with columns {THETA_NAMES}, got {theta.shape}"
        )
    bad = np.argwhere(~np.isfinite(theta))
    if bad.size:
        i, j = bad[0]
        raise ValueError(f"theta must be finite; DoF{i + 1} {THETA_NAMES[j]} = {theta[i, j]}")
    bad_p0 = np.flatnonzero(~((theta[:, P0] >= 0.0) & (theta[:, P0] <= 1.0)))
    if bad_p0.size:
        dofs = ", ".join(f"DoF{i + 1}" for i in bad_p0)
        raise ValueError(f"p0 must lie in [0, 1]; {dofs} got {theta[bad_p0, P0].tolist()}")
    return theta


def control_law(
    theta: np.ndarray,
    e: np.ndarray,
    de: np.ndarray,
    ie: np.ndarray,
    q_des: np.ndarray,
    dq_des: np.ndarray,
    ddq_des: np.ndarray,
) -> np.ndarray:
    """``u_raw = kp e + kd ė + ki ∫e + kpos q_des + kvel q̇_des + kacc q̈_des``, (4,).

    Args:
        theta: (4, 7) parameters, columns :data:`THETA_NAMES`.
        e, de, ie: (4,) errors ``q_des - q`` (rad), ``q̇_des - q̇`` (rad/s) and their integral (rad*s).
        q_des, dq_des, ddq_des: (4,) reference, rad, rad/s, rad/s^2.
    """
    fb = theta[:, KP] * e + theta[:, KD] * de + theta[:, KI] * ie
    ff = theta[:, KPOS] * q_des + theta[:, KVEL] * dq_des + theta[:, KACC] * ddq_des
    return fb + ff


class PIDFF:
    """PID + feedforward controller with an integral state, one control tick per call.

    Integral: right-rectangle rule with the control period, ``I_t = I_{t-1} + dt * e_t``
    (the current error is included in the current output), ``I_0 = 0`` after :meth:`reset`.

    Anti-windup by conditional integration: the integral is not advanced on a tick where the
    output, with the advanced integral, would leave [-1, 1] on the side the error pushes
    towards (``|u_raw| > 1`` and ``sign(u_raw) == sign(e)``), per DoF. It keeps integrating
    while that helps bring ``u_raw`` back inside [-1, 1].

    Args:
        theta: (4, 7) parameters, columns :data:`THETA_NAMES`, units in the module docstring.
        dt: control period, s.
    """

    def __init__(self, theta: np.ndarray, dt: float) -> None:
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive control period in s, got {dt}")
        self.theta = check_theta(theta)
        self.dt = float(dt)
        self.integral = np.zeros(N_DOF)

    @property
    def p0(self) -> np.ndarray:
        """(4,) co-contraction, normalized [0, 1]."""
        return self.theta[:, P0]

    def reset(self) -> None:
        """Zero the integral error (start of a rollout)."""
        self.integral = np.zeros(N_DOF)

    def __call__(
        self, q: np.ndarray, dq: np.ndarray, q_des: np.ndarray, dq_des: np.ndarray, ddq_des: np.ndarray
    ) -> np.ndarray:
        """One control tick: (4,) measured ``q`` (rad), ``dq`` (rad/s) and reference -> (4,) ``u_raw``."""
        e = np.asarray(q_des, dtype=float) - np.asarray(q, dtype=float)
        de = np.asarray(dq_des, dtype=float) - np.asarray(dq, dtype=float)
        advanced = self.integral + self.dt * e
        u = control_law(self.theta, e, de, advanced, q_des, dq_des, ddq_des)
        winding = (np.abs(u) > 1.0) & (np.sign(u) == np.sign(e))
        if winding.any():
            advanced = np.where(winding, self.integral, advanced)
            u = control_law(self.theta, e, de, advanced, q_des, dq_des, ddq_des)
        self.integral = advanced
        return u
