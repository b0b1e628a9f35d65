"""``SimulatedArm``: the MuJoCo arm with muscles, pneumatics, transmission and sensors.

Per physics step (1 kHz by default) the muscle model runs between ``mj_step1`` and
``mj_step2`` (after ``mj_step`` the tendon lengths would lag one step): from the joint
state it computes each muscle's contraction, tendon tension, joint torque and the
tension-dependent Bowden friction, advances the 1 kHz pressure loop (the robot's FPGA,
paper appendix ``ssec:software``), the valves and the chamber pressures, and the shared
supply. Every ``control_period`` the arm reports an :class:`Observation`.

The friction that the cables add is handed to MuJoCo as the joint's ``frictionloss``
(dry friction solved by the constraint solver, so the joint can stick); it takes effect
from the next physics step.

Speed: a whole control period (``mj_step1``, muscle kernel, ``mj_step2``, times the
number of physics steps) runs inside one numba-compiled loop that calls MuJoCo's C
library directly, so Python is entered once per control period, not once per physics step.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import llvmlite.binding as llvm
import mujoco
import numpy as np
from numba import njit, types

from pamarm.config import ConfigError
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.interface import N_DOF, N_MUSCLES, Observation, check_pressures
from pamarm.robot.model import load_model
from pamarm.robot.muscle import BAR, braid_constants
from pamarm.robot.pneumatics import (
    P_ATM,
    R_AIR,
    iso6358_mass_flow,
    pressure_rate,
    volume_ratio,
    volume_ratio_slope,
)
from pamarm.robot.sensors import EncoderChannel
from pamarm.robot.transmission import tendon_tension


def _register_mujoco_steps() -> tuple[types.ExternalFunction, types.ExternalFunction]:
    """``mj_step1`` and ``mj_step2`` of the MuJoCo library that the ``mujoco`` package loaded,
    as external functions numba links by name (so the compiled loop can be cached on disk)."""
    (path,) = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))[-1:]
    lib = ctypes.CDLL(str(path))
    signature = types.void(types.voidptr, types.voidptr)
    steps = []
    for name in ("mj_step1", "mj_step2"):
        llvm.add_symbol(name, ctypes.cast(getattr(lib, name), ctypes.c_void_p).value)
        steps.append(types.ExternalFunction(name, signature))
    return steps[0], steps[1]


_mj_step1, _mj_step2 = _register_mujoco_steps()

# Columns of the per-muscle parameter table passed to the kernel.
_SIGN, _R, _L0, _EPS_N, _COMPLIANCE, _V0 = range(6)
# Entries of the scalar parameter vector.
(_AREA, _A, _B, _K, _PTH, _KEL, _KEXT, _STROKE, _C, _BCRIT, _SPOOL_ALPHA, _KP, _KI) = range(13)
(_N, _TEMP, _VDEAD, _PSET, _VSUP, _CREG, _COSA0, _DT, _PULL, _VOLCHG, _SHARED) = range(13, 24)


@njit(cache=True)
def _muscle_step(
    qpos: np.ndarray,
    qvel: np.ndarray,
    qfrc: np.ndarray,
    frictionloss: np.ndarray,
    p_des: np.ndarray,
    noise: np.ndarray,
    state: np.ndarray,
    mp: np.ndarray,
    dofp: np.ndarray,
    sp: np.ndarray,
) -> None:
    """One physics step of the eight muscles, in place.

    Reads ``qpos``/``qvel`` (4,), writes ``qfrc`` (4, N*m) and ``frictionloss`` (4, N*m).
    ``p_des`` (8) is gauge Pa, ``noise`` (8) the pressure-sensor noise in Pa. ``state``
    (33) holds, in order, the chamber pressures (8, absolute Pa), valve spools (8, -1..1),
    pressure-loop integrals (8, bar*s), tendon tensions (8, N) and the supply pressure
    (absolute Pa). ``mp`` (8, 6) and ``dofp`` (4, 3: capstan cosh, sinh, Coulomb N*m) and
    ``sp`` hold the parameters.
    """
    p, spool, integ, tension = state[0:8], state[8:16], state[16:24], state[24:32]
    pull_only, volume_change, shared_supply = sp[_PULL] > 0.0, sp[_VOLCHG] > 0.0, sp[_SHARED] > 0.0
    dt = sp[_DT]
    for j in range(4):
        qfrc[j] = 0.0
        frictionloss[j] = dofp[j, 2]
    drawn = 0.0
    for m in range(8):
        j = m // 2
        s, r, l0 = mp[m, _SIGN], mp[m, _R], mp[m, _L0]
        eps_g = mp[m, _EPS_N] + s * r * qpos[j] / l0
        t, eps = tendon_tension(
            p[m] - P_ATM,
            eps_g,
            mp[m, _COMPLIANCE],
            sp[_AREA],
            sp[_A],
            sp[_B],
            sp[_K],
            sp[_PTH],
            sp[_KEL],
            sp[_KEXT],
            sp[_STROKE],
            pull_only,
        )
        tension[m] = t
        qfrc[j] += s * r * dofp[j, 0] * t
        frictionloss[j] += r * dofp[j, 1] * t

        if volume_change:
            vol = mp[m, _V0] * volume_ratio(eps, sp[_COSA0]) + sp[_VDEAD]
            dvol = mp[m, _V0] * volume_ratio_slope(eps, sp[_COSA0]) * s * r * qvel[j] / l0
        else:
            vol = mp[m, _V0] + sp[_VDEAD]
            dvol = 0.0
        err = (p_des[m] - (p[m] + noise[m] - P_ATM)) / BAR
        cmd = sp[_KP] * err + sp[_KI] * integ[m]
        if -1.0 < cmd < 1.0 or cmd * err < 0.0:
            integ[m] += err * dt
        cmd = min(max(cmd, -1.0), 1.0)
        spool[m] += sp[_SPOOL_ALPHA] * (cmd - spool[m])
        x = spool[m]
        m_in = iso6358_mass_flow(sp[_C] * x, sp[_BCRIT], state[32], p[m]) if x > 0.0 else 0.0
        m_out = iso6358_mass_flow(-sp[_C] * x, sp[_BCRIT], p[m], P_ATM) if x < 0.0 else 0.0
        p[m] += dt * pressure_rate(p[m], vol, dvol, m_in - m_out, sp[_N], sp[_TEMP])
        p[m] = max(p[m], 0.5e5)
        drawn += m_in
    if shared_supply:
        m_reg = iso6358_mass_flow(sp[_CREG], sp[_BCRIT], sp[_PSET], state[32])
        state[32] += dt * sp[_N] * R_AIR * sp[_TEMP] * (m_reg - drawn) / sp[_VSUP]


@njit(cache=True)
def _control_period(
    model_ptr: int,
    data_ptr: int,
    qpos: np.ndarray,
    qvel: np.ndarray,
    qacc: np.ndarray,
    qfrc: np.ndarray,
    frictionloss: np.ndarray,
    p_des: np.ndarray,
    noise: np.ndarray,
    state: np.ndarray,
    mp: np.ndarray,
    dofp: np.ndarray,
    sp: np.ndarray,
    log: np.ndarray,
) -> None:
    """``len(noise)`` physics steps: ``mj_step1``, :func:`_muscle_step`, ``mj_step2``.

    ``log`` is (len(noise), 20) true ``qpos``, ``qvel``, ``qacc`` and chamber pressures
    (absolute Pa) after each step, or (0, 20) to keep no log.
    """
    keep = log.shape[0] > 0
    for k in range(noise.shape[0]):
        _mj_step1(model_ptr, data_ptr)
        _muscle_step(qpos, qvel, qfrc, frictionloss, p_des, noise[k], state, mp, dofp, sp)
        _mj_step2(model_ptr, data_ptr)
        if keep:
            log[k, 0:4] = qpos
            log[k, 4:8] = qvel
            log[k, 8:12] = qacc
            log[k, 12:20] = state[0:8]


class SimulatedArm:
    """The simulated four-DoF muscular arm (implements :class:`pamarm.robot.interface.Robot`).

    Args:
        config: an :class:`ArmConfig`, a path to a TOML file, or ``None`` for
            ``pamarm/configs/arm.toml``.
        seed: seed of the sensor noise; the same seed and inputs give bit-identical
            observations.
        log_physics: keep the true joint state at every physics step in
            :attr:`physics_log`, one (n_substeps, 21) block per control period with
            columns t, q (4), dq (4), ddq (4), p (8, bar) (for peaks at the physics rate).
    """

    def __init__(self, config: ArmConfig | str | None = None, seed: int = 0, log_physics: bool = False):
        cfg = config if isinstance(config, ArmConfig) else load_arm_config(config)
        self.config = cfg
        pn, mu, tr, ph, ni = cfg.pneumatics, cfg.muscle, cfg.transmission, cfg.physics, cfg.nonideal
        self.p_min = np.array(pn.p_min, dtype=float)
        self.p_max = np.array(pn.p_max, dtype=float)
        bad = np.flatnonzero(self.p_min >= self.p_max)
        if bad.size:
            raise ConfigError(
                f"pneumatics.p_min must be below pneumatics.p_max for every muscle; muscles {bad.tolist()} "
                f"have p_min {self.p_min[bad].tolist()} >= p_max {self.p_max[bad].tolist()} bar"
            )
        if pn.supply_pressure <= float(self.p_max.max()):
            raise ConfigError(
                f"pneumatics.supply_pressure ({pn.supply_pressure} bar) must exceed the largest p_max "
                f"({self.p_max.max()} bar)"
            )
        n_sub = ph.control_period / ph.timestep
        if abs(n_sub - round(n_sub)) > 1e-9:
            raise ConfigError(
                f"physics.control_period ({ph.control_period} s) must be a whole multiple of "
                f"physics.timestep ({ph.timestep} s)"
            )
        self.n_substeps = round(n_sub)
        self.dt = ph.control_period
        limit = math.radians(ph.joint_limit_deg)
        self.q_min = np.full(N_DOF, -limit)
        self.q_max = np.full(N_DOF, limit)

        self.model = load_model(ph.timestep, ph.joint_limit_deg)
        self.model.dof_armature[:] = ph.armature
        self.model.dof_damping[:] = tr.joint_damping if ni.joint_friction else 0.0
        self.data = mujoco.MjData(self.model)
        self._tool_site = self.model.site("tool").id

        a, b = braid_constants(math.radians(mu.alpha0_deg))
        sp = np.zeros(24)
        sp[[_AREA, _A, _B, _K, _PTH, _KEL, _KEXT, _STROKE]] = [
            math.pi * mu.r0**2,
            a,
            b,
            mu.k,
            mu.p_threshold * BAR,
            mu.k_elastic,
            mu.k_extension,
            mu.stroke_max,
        ]
        spool_alpha = 1.0 - math.exp(-ph.timestep / pn.valve_time_constant) if ni.valve_dynamics else 1.0
        sp[[_C, _BCRIT, _SPOOL_ALPHA, _KP, _KI]] = [
            pn.sonic_conductance,
            pn.critical_ratio,
            spool_alpha,
            pn.loop_kp,
            pn.loop_ki,
        ]
        sp[[_N, _TEMP, _VDEAD, _PSET, _VSUP, _CREG, _COSA0, _DT]] = [
            pn.polytropic_n,
            pn.temperature,
            pn.dead_volume,
            pn.supply_pressure * BAR + P_ATM,
            pn.supply_volume,
            pn.regulator_conductance,
            math.cos(math.radians(mu.alpha0_deg)),
            ph.timestep,
        ]
        sp[[_PULL, _VOLCHG, _SHARED]] = [ni.tendon_slack, ni.volume_change, ni.shared_supply]
        self._sp = sp
        mp = np.zeros((N_MUSCLES, 6))
        for m in range(N_MUSCLES):
            j = m // 2
            l0 = mu.rest_length[j]
            mp[m] = [
                1.0 if m % 2 == 0 else -1.0,
                tr.pulley_radius[j],
                l0,
                mu.neutral_contraction[j],
                1.0 / (tr.tendon_stiffness * l0) if ni.tendon_compliance else 0.0,
                math.pi * mu.r0**2 * l0,
            ]
        self._mp = mp
        mu_theta = np.array(tr.capstan_mu_theta) if ni.bowden_friction else np.zeros(N_DOF)
        coulomb = np.array(tr.joint_coulomb) if ni.joint_friction else np.zeros(N_DOF)
        self._dofp = np.stack([np.cosh(mu_theta), np.sinh(mu_theta), coulomb], axis=1)
        self._noise_std = cfg.sensors.pressure_noise_std * BAR if ni.pressure_noise else 0.0
        resolution = np.radians(cfg.sensors.encoder_resolution_deg) if ni.encoder_quantisation else None
        delay = cfg.sensors.feedback_delay_cycles if ni.feedback_delay else 0
        self._encoders = EncoderChannel(resolution, delay, self.dt)

        self._state = np.zeros(4 * N_MUSCLES + 1)
        self._p = self._state[0:8]
        self.tension = self._state[24:32]
        self._seed = seed
        self.log_physics = log_physics
        self.physics_log: list[np.ndarray] = []
        self.reset()

    @property
    def pressures(self) -> np.ndarray:
        """(8,) true chamber pressures, bar (gauge)."""
        return (self._p - P_ATM) / BAR

    @property
    def supply_pressure(self) -> float:
        """Pressure of the shared supply, bar (gauge)."""
        return float((self._state[32] - P_ATM) / BAR)

    @property
    def q_true(self) -> np.ndarray:
        """(4,) true joint angles, rad."""
        return self.data.qpos.copy()

    @property
    def dq_true(self) -> np.ndarray:
        """(4,) true joint velocities, rad/s."""
        return self.data.qvel.copy()

    def reset(self, q0: np.ndarray | None = None, seed: int | None = None) -> Observation:
        """Put the arm at rest at ``q0`` (rad, default zero) with every muscle at ``p_min``.

        ``seed`` (optional) reseeds the sensor noise for this and later episodes.
        """
        if seed is not None:
            self._seed = seed
        self._rng = np.random.default_rng(self._seed)
        q = np.zeros(N_DOF) if q0 is None else np.asarray(q0, dtype=float)
        if q.shape != (N_DOF,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q0 must be 4 finite joint angles in rad, got {q0!r}")
        if np.any(q < self.q_min) or np.any(q > self.q_max):
            raise ValueError(
                f"q0 must lie inside the joint limits +-{self.q_max[0]:.4f} rad, got {q.tolist()}"
            )
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q
        mujoco.mj_forward(self.model, self.data)
        self._state[:] = 0.0
        self._p[:] = self.p_min * BAR + P_ATM
        self._state[32] = self._sp[_PSET]
        self._p_des = self.p_min.copy()
        self._encoders.reset(q)
        self.physics_log = []
        self._qpos, self._qvel, self._qacc = self.data.qpos, self.data.qvel, self.data.qacc
        self._qfrc, self._friction = self.data.qfrc_applied, self.model.dof_frictionloss
        self._friction[:] = self._dofp[:, 2]
        return self._observe(np.zeros(N_MUSCLES, dtype=bool), np.zeros(N_MUSCLES))

    def step(self, p_des: np.ndarray) -> Observation:
        """Apply (8,) desired pressures (bar) for one control period; clip to the limits."""
        p_cmd, clipped = check_pressures(p_des, self.p_min, self.p_max)
        self._p_des = p_cmd
        p_des_pa = p_cmd * BAR
        n = self.n_substeps
        noise = self._rng.standard_normal((n + 1, N_MUSCLES)) * self._noise_std
        log = np.zeros((n if self.log_physics else 0, 20))
        _control_period(
            self.model._address,
            self.data._address,
            self._qpos,
            self._qvel,
            self._qacc,
            self._qfrc,
            self._friction,
            p_des_pa,
            noise[:n],
            self._state,
            self._mp,
            self._dofp,
            self._sp,
            log,
        )
        if self.log_physics:
            t0 = self.data.time - n * self.model.opt.timestep
            times = t0 + self.model.opt.timestep * np.arange(1, n + 1)
            log[:, 12:20] = (log[:, 12:20] - P_ATM) / BAR
            self.physics_log.append(np.column_stack([times, log]))
        return self._observe(clipped, noise[n])

    def vent(self) -> Observation:
        """Safe state: every muscle commanded to its minimum pressure for one control period."""
        return self.step(self.p_min)

    def _observe(self, clipped: np.ndarray, noise_pa: np.ndarray) -> Observation:
        q, dq = self._encoders.read(self._qpos)
        p_meas = (self._p + noise_pa - P_ATM) / BAR
        return Observation(
            t=float(self.data.time), q=q, dq=dq, p=p_meas, p_des=self._p_des.copy(), clipped=clipped
        )
