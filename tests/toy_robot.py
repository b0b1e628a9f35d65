"""Small robots implementing the ``Robot`` protocol, for testing the control layer without the simulator."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pamarm.robot.interface import N_DOF, N_MUSCLES, Observation, check_pressures

P_MIN = np.array([0.3, 0.5, 0.4, 0.6, 0.3, 0.5, 0.2, 0.4])
P_MAX = np.full(N_MUSCLES, 3.0)
Q_LIM = np.deg2rad(85.0)


class ToyArm:
    """Four independent damped second-order joints driven by the normalized pressure difference.

    ``q̈ = ω² (gain * d - q) - 2 ζ ω q̇`` with ``d = x_agonist - x_antagonist`` and
    ``x = (p - p_min) / (p_max - p_min)``, so ``u = ±1`` under ``eq:dpcorr`` at ``p0 = 0.5``
    moves the joint to ``±gain`` rad. Pressures follow commands instantly; the observed angle
    is ``delay`` control periods old.
    """

    def __init__(self, omega: float = 15.0, zeta: float = 0.7, gain: float = 1.2, delay: int = 1) -> None:
        self.dt = 0.01
        self.p_min, self.p_max = P_MIN.copy(), P_MAX.copy()
        self.q_min, self.q_max = np.full(N_DOF, -Q_LIM), np.full(N_DOF, Q_LIM)
        self.omega, self.zeta, self.gain, self.delay = omega, zeta, gain, delay
        self.vented = 0
        self.seeds: list[int | None] = []
        self.reset()

    def reset(self, seed: int | None = None, q0: np.ndarray | None = None) -> Observation:
        """Noise-free, so ``seed`` changes nothing; it is recorded in :attr:`seeds`."""
        self.seeds.append(seed)
        self.t = 0.0
        self.q = np.zeros(N_DOF) if q0 is None else np.array(q0, dtype=float)
        self.dq = np.zeros(N_DOF)
        self.p = self.p_min.copy()
        self._history = [(self.q.copy(), self.dq.copy())] * (self.delay + 1)
        return self._observe(self.p)

    def step(self, p_des: np.ndarray) -> Observation:
        p, clipped = check_pressures(p_des, self.p_min, self.p_max)
        self.p = p
        x = (p - self.p_min) / (self.p_max - self.p_min)
        target = self.gain * (x[0::2] - x[1::2])
        substeps = 10
        h = self.dt / substeps
        for _ in range(substeps):
            ddq = self.omega**2 * (target - self.q) - 2.0 * self.zeta * self.omega * self.dq
            self.dq = self.dq + h * ddq
            self.q = self.q + h * self.dq
        self.t += self.dt
        self._history = [*self._history[1:], (self.q.copy(), self.dq.copy())]
        return self._observe(p, clipped)

    def vent(self) -> Observation:
        self.vented += 1
        return self.step(self.p_min)

    def _observe(self, p_des: np.ndarray, clipped: np.ndarray | None = None) -> Observation:
        q, dq = self._history[0]
        flags = np.zeros(N_MUSCLES, dtype=bool) if clipped is None else clipped
        return Observation(
            t=self.t, q=q.copy(), dq=dq.copy(), p=self.p.copy(), p_des=p_des.copy(), clipped=flags
        )


class ScriptedArm:
    """A robot whose joints follow ``motion(t) -> (q (4,), dq (4,))`` whatever it is commanded."""

    def __init__(self, motion: Callable[[float], tuple[np.ndarray, np.ndarray]]) -> None:
        self.dt = 0.01
        self.p_min, self.p_max = P_MIN.copy(), P_MAX.copy()
        self.q_min, self.q_max = np.full(N_DOF, -Q_LIM), np.full(N_DOF, Q_LIM)
        self.motion = motion
        self.vented = 0
        self.steps = 0
        self.t = 0.0
        self.seeds: list[int | None] = []

    def reset(self, seed: int | None = None, q0: np.ndarray | None = None) -> Observation:
        """Scripted: ``seed`` and ``q0`` change nothing; ``seed`` is recorded in :attr:`seeds`."""
        self.seeds.append(seed)
        self.t, self.steps = 0.0, 0
        return self._observe(self.p_min)

    def step(self, p_des: np.ndarray) -> Observation:
        self.steps += 1
        self.t = self.steps * self.dt
        return self._observe(np.asarray(p_des, dtype=float))

    def vent(self) -> Observation:
        self.vented += 1
        return self.step(self.p_min)

    def _observe(self, p: np.ndarray) -> Observation:
        q, dq = self.motion(self.t)
        return Observation(
            t=self.t, q=q, dq=dq, p=p.copy(), p_des=p.copy(), clipped=np.zeros(N_MUSCLES, dtype=bool)
        )
