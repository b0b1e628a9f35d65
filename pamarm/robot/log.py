"""Episode logs of the robot server: one Parquet file per episode, one row per control period.

Columns (DoF and muscle labels 1-based; muscle ``DoFi_agonist`` / ``DoFi_antagonist``):

* ``t`` (s): the backend's time since the episode's reset; ``t_wall`` (s): wall-clock time of
  the period since the episode's start (``time.perf_counter``);
* ``p_req_<muscle>`` (bar): the pressures the client requested (NaN where none was: a vent
  or a held command); ``p_des_<muscle>`` (bar): the pressures applied, after clipping;
* ``p_<muscle>`` (bar): measured pressures; ``q_DoFi`` (rad), ``dq_DoFi`` (rad/s): encoder readings;
* ``clipped_<muscle>`` (bool): the request was clipped to the limits;
* ``vented`` (bool): the period applied the vent (every muscle at ``p_min``);
* ``fault`` (str): why the server vented in this period (``""`` when it did not):
  ``watchdog``, ``joint_limit``, ``released``, ``shutdown``, ``backend``.

Row 0 is the observation returned by the reset (no command; ``p_req`` NaN). The file's
metadata (key ``pamarm``, JSON) holds the backend's description (arm configuration and its
hash), the seed, the mode, the code version and how the episode ended. Reading needs
``pyarrow`` and ``pandas`` (``pip install 'pamarm[server]'``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.errors import require
from pamarm.robot.interface import N_DOF, N_MUSCLES, Observation

METADATA_KEY = b"pamarm"
MUSCLES = tuple(f"DoF{i // 2 + 1}_{'agonist' if i % 2 == 0 else 'antagonist'}" for i in range(N_MUSCLES))
DOFS = tuple(f"DoF{i + 1}" for i in range(N_DOF))
FAULTS = ("watchdog", "joint_limit", "released", "shutdown", "backend")


class LogError(ValueError):
    """An episode log that is missing or cannot be read."""


_SLICES = {
    "p_req": N_MUSCLES,
    "p_des": N_MUSCLES,
    "p": N_MUSCLES,
    "q": N_DOF,
    "dq": N_DOF,
    "clipped": N_MUSCLES,
}
_ROW = 2 + sum(_SLICES.values()) + 1  # t, t_wall, the arrays above, vented
_COLUMNS = {
    name: slice(start, start + size)
    for name, size, start in zip(
        _SLICES, _SLICES.values(), np.cumsum([2, *_SLICES.values()])[:-1].tolist(), strict=True
    )
}


class EpisodeLog:
    """Rows of one episode, packed into a growing float64 table, written as Parquet by :meth:`write`.

    Args:
        metadata: JSON-able metadata stored with the file.
        capacity: initial number of rows (the table doubles when full).
    """

    def __init__(self, metadata: dict[str, Any], capacity: int = 1024) -> None:
        self.metadata = dict(metadata)
        self._start = time.perf_counter()
        self._table = np.empty((capacity, _ROW))
        self._faults: list[str] = []

    def __len__(self) -> int:
        return len(self._faults)

    def record(
        self, wall: float, p_req: np.ndarray | None, obs: Observation, vented: bool, fault: str
    ) -> None:
        """One control period: wall time (``time.perf_counter``, s), the request (or None), the result."""
        n = len(self._faults)
        if n == self._table.shape[0]:
            self._table = np.concatenate([self._table, np.empty_like(self._table)])
        row, c = self._table[n], _COLUMNS
        row[0], row[1], row[-1] = obs.t, wall - self._start, vented
        row[c["p_req"]] = np.nan if p_req is None else p_req
        row[c["p_des"]], row[c["p"]], row[c["q"]] = obs.p_des, obs.p, obs.q
        row[c["dq"]], row[c["clipped"]] = obs.dq, obs.clipped
        self._faults.append(fault)

    def write(self, path: Path, ended: str) -> Path:
        """Write the episode to ``path`` (a temporary file renamed into place); ``ended``: why it ended."""
        pa = require("pyarrow", "server")
        pq = require("pyarrow.parquet", "server")
        table = self._table[: len(self._faults)]
        columns: dict[str, Any] = {"t": table[:, 0], "t_wall": table[:, 1]}
        for name, where in _COLUMNS.items():
            labels = DOFS if _SLICES[name] == N_DOF else MUSCLES
            for label, values in zip(labels, table[:, where].T, strict=True):
                columns[f"{name}_{label}"] = values.astype(bool) if name == "clipped" else values
        columns["vented"] = table[:, -1].astype(bool)
        columns["fault"] = pa.array(self._faults, type=pa.string())
        arrow = pa.table(columns)
        meta = {**self.metadata, "ended": ended, "periods": len(self._faults)}
        arrow = arrow.replace_schema_metadata({METADATA_KEY: json.dumps(meta).encode("utf-8")})
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        pq.write_table(arrow, tmp)
        tmp.replace(path)
        return path


def load(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """``(pandas.DataFrame, metadata)`` of an episode log written by :class:`EpisodeLog`.

    Raises:
        LogError: the file is missing, not Parquet, or not a pamarm episode log.
    """
    pq = require("pyarrow.parquet", "server")
    require("pandas", "server")
    path = Path(path)
    if not path.is_file():
        raise LogError(f"episode log {str(path)!r} does not exist")
    try:
        table = pq.read_table(path)
    except Exception as err:  # pyarrow raises several types for a corrupt file
        raise LogError(f"episode log {str(path)!r} is not a readable Parquet file: {err}") from err
    raw = (table.schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise LogError(f"{str(path)!r} is a Parquet file without pamarm episode metadata (key 'pamarm')")
    try:
        metadata = json.loads(raw)
    except json.JSONDecodeError as err:
        raise LogError(f"{str(path)!r}: the episode metadata is not valid JSON: {err}") from err
    return table.to_pandas(), metadata


def summary(path: str | Path) -> dict[str, Any]:
    """A short description of one episode log: size, duration, faults, clipping, ranges per DoF."""
    frame, metadata = load(path)
    faults = frame["fault"][frame["fault"] != ""]
    first_fault = None
    if len(faults):
        k = int(faults.index[0])
        first_fault = {"fault": str(faults.iloc[0]), "t": float(frame["t"].iloc[k]), "row": k}
    q = {d: frame[f"q_{d}"].to_numpy() for d in DOFS}
    return {
        "path": str(path),
        "backend": metadata.get("backend"),
        "mode": metadata.get("mode"),
        "seed": metadata.get("seed"),
        "arm_config_hash": metadata.get("arm_config_hash"),
        "code_version": metadata.get("code_version"),
        "ended": metadata.get("ended"),
        "periods": len(frame),
        "duration_s": float(frame["t"].iloc[-1] - frame["t"].iloc[0]) if len(frame) else 0.0,
        "vented_periods": int(frame["vented"].sum()),
        "clipped_periods": int(frame[[f"clipped_{m}" for m in MUSCLES]].any(axis=1).sum()),
        "first_fault": first_fault,
        "faults": {
            name: int((frame["fault"] == name).sum()) for name in FAULTS if (frame["fault"] == name).any()
        },
        "q_range_deg": {
            d: [float(np.rad2deg(v.min())), float(np.rad2deg(v.max()))] for d, v in q.items() if v.size
        },
    }
