"""Whether a configuration can be simulated stably at its physics step (docs/calibration.md, "Stability").

The muscle torques enter MuJoCo explicitly (computed from the joint angles at the start of
each physics step, between ``mj_step1`` and ``mj_step2``), so the muscles and tendons act on
the joints as an explicit spring. Semi-implicit Euler on ``M ddq = -K q`` is stable only while
``h * omega < 2`` with ``omega^2`` the largest eigenvalue of ``M^-1 K``. ``K`` is bounded per
DoF by the stiffest the pair can be anywhere in the joint range at ``p_max``:

    k_muscle = |dF/d eps| <= 2 A (p_max - p_th)+ a k (1 - k eps_min) + K_el + K_ext   (N)
    k_series = 1 / (L0 / k_muscle + 1 / k_t)                                          (N/m)
    K_j      = sum over the pair of r^2 cosh(mu theta) k_series                       (N*m/rad)

with ``eps_min = eps_n - r q_stop / L0`` the most stretched contraction. ``M`` is the joint
inertia (with armature) at the poses where it is smallest. The configuration is refused when
``h * omega >= STABILITY_LIMIT = 2``. Since ``K`` is an upper bound (both muscles of a pair at
their stiffest at once) and the viscous joint damping, integrated implicitly, only helps, this
is a sufficient condition: it refuses every combination seen to diverge and some that would
survive by luck.
"""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np

from pamarm.config import ConfigError
from pamarm.robot.arm_config import ArmConfig
from pamarm.robot.interface import N_DOF
from pamarm.robot.muscle import BAR, braid_constants

STABILITY_LIMIT = 2.0
"""``h * omega`` at which semi-implicit Euler on an undamped explicit spring turns unstable."""


def pair_stiffness(cfg: ArmConfig) -> np.ndarray:
    """(4,) upper bound of each muscle pair's torque stiffness on its joint, N*m/rad."""
    mu, tr, pn, ni = cfg.muscle, cfg.transmission, cfg.pneumatics, cfg.nonideal
    a, _b = braid_constants(math.radians(mu.alpha0_deg))
    area = math.pi * mu.r0**2
    q_stop = math.radians(cfg.physics.joint_limit_deg)
    mu_theta = np.array(tr.capstan_mu_theta) if ni.bowden_friction else np.zeros(N_DOF)
    stiffness = np.zeros(N_DOF)
    for j in range(N_DOF):
        r, l0 = tr.pulley_radius[j], mu.rest_length[j]
        eps_min = mu.neutral_contraction[j] - r * q_stop / l0
        for m in (2 * j, 2 * j + 1):
            dp = max(pn.p_max[m] - mu.p_threshold, 0.0) * BAR
            k_muscle = 2.0 * area * dp * a * mu.k * abs(1.0 - mu.k * eps_min) + mu.k_elastic + mu.k_extension
            compliance = l0 / k_muscle + (1.0 / tr.tendon_stiffness if ni.tendon_compliance else 0.0)
            stiffness[j] += r**2 * math.cosh(mu_theta[j]) / compliance
    return stiffness


def max_frequency(cfg: ArmConfig, model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Largest natural frequency of the muscle-driven joints, rad/s, over the inertia-minimizing poses.

    Uses ``data`` as scratch (it is left at the last pose probed; reset it afterwards).
    """
    k = pair_stiffness(cfg)
    q_stop = math.radians(cfg.physics.joint_limit_deg)
    inertia = np.zeros((model.nv, model.nv))
    worst = 0.0
    for q2, q3 in itertools.product((-q_stop, 0.0, q_stop), repeat=2):
        data.qpos[:] = [0.0, q2, q3, 0.0]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, inertia)
        eig = np.linalg.eigvals(np.linalg.solve(inertia, np.diag(k)))
        worst = max(worst, float(np.sqrt(np.max(eig.real))))
    return worst


def check_stability(cfg: ArmConfig, model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Refuse a configuration whose physics step is too long for its stiffest joint.

    Raises:
        ConfigError: naming the keys involved, the limit and the value found.
    """
    omega = max_frequency(cfg, model, data)
    h = cfg.physics.timestep
    limit = STABILITY_LIMIT
    if h * omega >= limit:
        raise ConfigError(
            f"physics.timestep ({h} s) is too long for this arm: the muscles and tendons "
            f"(transmission.tendon_stiffness, pneumatics.p_max, muscle.k_extension) on the joint inertia "
            f"(physics.armature) give a natural frequency of {omega:.0f} rad/s, and timestep * frequency = "
            f"{h * omega:.2f} must stay below {limit}; allowed: timestep "
            f"< {limit / omega:.2e} s (see docs/calibration.md, section Stability)"
        )
