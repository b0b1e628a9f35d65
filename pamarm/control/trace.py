"""``Trace``: what a rollout returns and what losses, plots and the store consume."""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import StrEnum
from pathlib import Path

import numpy as np


class Status(StrEnum):
    """How a rollout ended: ``OK`` ran to the end, ``ABORTED`` was stopped by the safety monitor."""

    OK = "ok"
    ABORTED = "aborted"


@dataclass(frozen=True)
class Trace:
    """One rollout at the control rate, N samples (all angles rad, pressures bar).

    Attributes:
        t: (N,) time, s.
        q, dq: (N, 4) measured joint angles (rad) and estimated velocities (rad/s).
        q_des, dq_des, ddq_des: (N, 4) reference angle, velocity and acceleration.
        u_raw: (N, 4) controller output before clipping to [-1, 1].
        u: (N, 4) controller output after clipping, what the co-contraction map used.
        p_des: (N, 8) desired pressures sent to the robot, bar.
        p: (N, 8) measured pressures, bar.
        status: how the rollout ended.
        reason: why it was aborted ("" when ``status`` is OK).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_des: np.ndarray
    dq_des: np.ndarray
    ddq_des: np.ndarray
    u_raw: np.ndarray
    u: np.ndarray
    p_des: np.ndarray
    p: np.ndarray
    status: Status = Status.OK
    reason: str = ""

    @property
    def aborted(self) -> bool:
        return self.status is Status.ABORTED

    def save(self, path: str | Path) -> None:
        """Write the trace to a compressed ``.npz`` file."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("status", "reason")}
        np.savez_compressed(path, status=str(self.status), reason=self.reason, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """Read a trace written by :meth:`save`."""
        with np.load(path) as data:
            kwargs = {f.name: data[f.name] for f in fields(cls) if f.name not in ("status", "reason")}
            return cls(status=Status(str(data["status"])), reason=str(data["reason"]), **kwargs)
