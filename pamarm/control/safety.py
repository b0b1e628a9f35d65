"""Safety monitor of a rollout (``ssec:pid``): stop unbounded instabilities, let bounded ones run.

:class:`SafetyConfig` holds the monitor's settings (the ``[safety]`` table of
``pamarm/configs/control.toml``, and the defaults of :class:`SafetyMonitor`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pamarm.config import param
from pamarm.robot.interface import N_DOF, Observation

_SAFE = "choice: stop unbounded instabilities only (ssec:pid)"


@dataclass(frozen=True)
class SafetyConfig:
    """Settings of :class:`SafetyMonitor` (``[safety]`` in ``pamarm/configs/control.toml``)."""

    margin_deg: float = param(5.0, unit="deg", lo=0.0, hi=45.0, source=_SAFE + "; joint limits are ±85°")
    window_s: float = param(0.5, unit="s", lo=0.02, hi=10.0, source=_SAFE)
    growth: float = param(1.5, unit="1", lo=1.01, hi=100.0, source=_SAFE)
    n_growing: int = param(3, unit="1", lo=1, hi=100, source=_SAFE)
    floor_deg: float = param(3.0, unit="deg", lo=0.0, hi=90.0, source=_SAFE)

    def monitor(self) -> SafetyMonitor:
        """A monitor with these settings (angles converted to rad)."""
        return SafetyMonitor(
            margin=float(np.deg2rad(self.margin_deg)),
            window=self.window_s,
            growth=self.growth,
            n_growing=self.n_growing,
            floor=float(np.deg2rad(self.floor_deg)),
        )


_DEFAULT = SafetyConfig()


class SafetyMonitor:
    """Detects an unbounded instability from the observations of one rollout.

    Rules, checked on every observation, first match wins:

    1. non-finite: any non-finite ``q``, ``dq`` or ``p``;
    2. joint margin: ``q_i > q_max_i - margin`` or ``q_i < q_min_i + margin`` (limits from the robot);
    3. growing oscillation, which anticipates rule 2 by one window: the tracking error
       ``e = q_des - q`` is cut into consecutive windows of ``window`` s; a window's
       oscillation energy is the variance of ``e`` over it (its mean, a steady lag, removed),
       per DoF. The rule fires for DoF ``i`` when (a) the energy grew by at least ``growth``
       from each window to the next over ``n_growing`` consecutive window pairs, (b) every
       window in that run had an RMS deviation of at least ``floor``, and (c) one more window
       of the latest growth would carry the joint past the margin: ``max q + (√r - 1) A``
       or ``min q - (√r - 1) A`` beyond the margin, with ``r`` the latest energy ratio and
       ``A = max |e - mean e|`` over the last window. A steady bounded oscillation keeps a
       constant energy (to within sampling ripple, far below a factor 1.5 when the window
       spans a period) and never fires; nor does a limit cycle building up to an amplitude
       inside the margin (``ssec:pid``'s bounded instabilities run to the end).

    Defaults are those of :class:`SafetyConfig` (``[safety]`` in ``pamarm/configs/control.toml``).

    Args:
        margin: distance inside the joint limits that must not be crossed, rad.
        window: energy window, s.
        growth: minimal energy ratio between consecutive windows, > 1.
        n_growing: number of consecutive growing window pairs, >= 1.
        floor: RMS deviation below which a window never counts as growing, rad.
    """

    def __init__(
        self,
        margin: float = float(np.deg2rad(_DEFAULT.margin_deg)),
        window: float = _DEFAULT.window_s,
        growth: float = _DEFAULT.growth,
        n_growing: int = _DEFAULT.n_growing,
        floor: float = float(np.deg2rad(_DEFAULT.floor_deg)),
    ) -> None:
        if not (margin >= 0.0 and window > 0.0 and growth > 1.0 and n_growing >= 1 and floor >= 0.0):
            raise ValueError(
                f"need margin >= 0, window > 0, growth > 1, n_growing >= 1, floor >= 0; got "
                f"{margin=}, {window=}, {growth=}, {n_growing=}, {floor=}"
            )
        self.margin = float(margin)
        self.window = float(window)
        self.growth = float(growth)
        self.n_growing = int(n_growing)
        self.floor = float(floor)
        self.start(np.full(N_DOF, -np.inf), np.full(N_DOF, np.inf), 1.0)

    def start(self, q_min: np.ndarray, q_max: np.ndarray, dt: float) -> None:
        """Begin a rollout on a robot with (4,) joint limits ``q_min``, ``q_max`` (rad), period ``dt`` (s)."""
        self._lo = np.asarray(q_min, dtype=float) + self.margin
        self._hi = np.asarray(q_max, dtype=float) - self.margin
        self._per_window = max(1, round(self.window / dt))
        self._q: list[np.ndarray] = []
        self._e: list[np.ndarray] = []
        self._energies: list[np.ndarray] = []

    def check(self, obs: Observation, q_des: np.ndarray) -> str:
        """Check one observation against reference angles ``q_des`` (4,), rad; "" if safe, else the reason."""
        q = np.asarray(obs.q, dtype=float)
        if not (np.isfinite(q).all() and np.isfinite(obs.dq).all() and np.isfinite(obs.p).all()):
            for name in ("q", "dq", "p"):
                bad = np.flatnonzero(~np.isfinite(np.asarray(getattr(obs, name), dtype=float)))
                if bad.size:
                    where = (
                        f"muscle(s) {bad.tolist()}" if name == "p" else ", ".join(f"DoF{b + 1}" for b in bad)
                    )
                    return f"t={obs.t:.3f} s: non-finite {name} at {where}"
        if ((q > self._hi) | (q < self._lo)).any():
            i = int(np.flatnonzero((q > self._hi) | (q < self._lo))[0])
            return (
                f"t={obs.t:.3f} s: DoF{i + 1} at {np.rad2deg(q[i]):.1f} deg, beyond the safety margin "
                f"[{np.rad2deg(self._lo[i]):.1f}, {np.rad2deg(self._hi[i]):.1f}] deg"
            )
        self._q.append(q)
        self._e.append(np.asarray(q_des, dtype=float) - q)
        if len(self._e) < self._per_window:
            return ""
        return self._close_window(obs.t)

    def _close_window(self, t: float) -> str:
        q, e = np.array(self._q), np.array(self._e)
        self._q, self._e = [], []
        deviation = e - e.mean(axis=0)
        self._energies.append(np.mean(deviation**2, axis=0))
        if len(self._energies) <= self.n_growing:
            return ""
        energies = np.array(self._energies[-(self.n_growing + 1) :])
        growing = np.all(energies[1:] >= self.growth * energies[:-1], axis=0)
        growing &= np.all(energies >= self.floor**2, axis=0)
        reach = (np.sqrt(energies[-1] / np.maximum(energies[-2], 1e-300)) - 1.0) * np.abs(deviation).max(
            axis=0
        )
        growing &= (q.max(axis=0) + reach > self._hi) | (q.min(axis=0) - reach < self._lo)
        if not growing.any():
            return ""
        i = int(np.flatnonzero(growing)[0])
        rms = ", ".join(f"{r:.2f}" for r in np.rad2deg(np.sqrt(energies[:, i])))
        return (
            f"t={t:.3f} s: DoF{i + 1} oscillation growing over {self.n_growing} windows of {self.window} s "
            f"(RMS {rms} deg), heading past the safety margin"
        )
