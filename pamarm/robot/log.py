"""Episode logs of the robot server: one file per episode, one row per control period.

Columns (DoF and muscle labels 1-based; muscle ``DoFi_agonist`` / ``DoFi_antagonist``):

* ``t`` (s): the backend's time since the episode's reset; ``t_wall`` (s): wall-clock time of
  the period since the episode's start (``time.perf_counter``);
* ``p_req_<muscle>`` (bar): the pressures the client requested (NaN where none was: a vent
  or a held command); ``p_des_<muscle>`` (bar): the pressures applied, after clipping;
* ``p_<muscle>`` (bar): measured pressures; ``q_DoFi`` (rad), ``dq_DoFi`` (rad/s): encoder readings;
* ``clipped_<muscle>`` (bool): the request was clipped to the limits;
* ``vented`` (bool): the period applied the vent (every muscle at ``p_min``);
* ``late`` (bool): realtime: no new command had arrived, the period held the last one;
* ``fault`` (str): why the server vented in this period (``""`` when it did not), one of
  :data:`FAULTS`.

Row 0 is the observation returned by the reset (no command; ``p_req`` NaN). The file's
metadata (key ``pamarm``, JSON) holds the backend's description (arm configuration and its
hash), the seed, the mode, the code version and how the episode ended.

The server streams each episode while it runs (:class:`LogWriter`, a thread off the realtime
loop): rows go in blocks of at most one second into an Arrow IPC stream ``NAME.arrows``,
flushed to the operating system after every block and at every vent; when the episode ends the
stream becomes ``NAME.parquet`` (with the ending and the episode's counters in the metadata)
and the stream file is removed. A stream left by a killed server is a log too: :func:`load`
reads every complete block (its metadata has ``"ended": None``). Files are created
exclusively and never replaced. Reading and writing need ``pyarrow`` and ``pandas``
(``pip install 'pamarm[server]'``).
"""

from __future__ import annotations

import json
import logging
import math
import os
import queue
import struct
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.errors import require
from pamarm.robot.interface import N_DOF, N_MUSCLES, Observation

METADATA_KEY = b"pamarm"
MUSCLES = tuple(f"DoF{i // 2 + 1}_{'agonist' if i % 2 == 0 else 'antagonist'}" for i in range(N_MUSCLES))
DOFS = tuple(f"DoF{i + 1}" for i in range(N_DOF))
FAULTS = ("watchdog", "joint_limit", "released", "disconnected", "shutdown", "backend")
"""Values of the ``fault`` column (besides ``""``)."""
STREAM_SUFFIX = ".arrows"
"""An episode being written (or left by a killed server): an Arrow IPC stream."""
LOG_SUFFIX = ".parquet"
FLUSH_S = 1.0
"""Longest time a recorded row waits before it is handed to the writer, s."""
BLOCK_ROWS = 100
"""Rows handed to the writer at once at most (one second at the 10 ms period)."""
QUEUE_BLOCKS = 600
"""Most blocks waiting for the writer; more are dropped and counted (``rows_dropped``), never waited for."""

_log = logging.getLogger(__name__)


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
_ROW = 2 + sum(_SLICES.values()) + 2  # t, t_wall, the arrays above, vented, late
_VENTED, _LATE = _ROW - 2, _ROW - 1
_FAULT_CODES = {"": 0, **{name: k + 1 for k, name in enumerate(FAULTS)}}
_COLUMNS = {
    name: slice(start, start + size)
    for name, size, start in zip(
        _SLICES, _SLICES.values(), np.cumsum([2, *_SLICES.values()])[:-1].tolist(), strict=True
    )
}


_RECORD = struct.Struct(f"<{_ROW}d")
"""One packed row, in the order of the columns above."""
_NO_REQUEST = [math.nan] * N_MUSCLES


def _fill(
    table: np.ndarray,
    n: int,
    wall: float,
    p_req: np.ndarray | None,
    obs: Observation,
    vented: bool,
    late: bool,
) -> None:
    """Write one period into row ``n`` of the C-contiguous (rows, _ROW) float64 ``table``."""
    _RECORD.pack_into(
        table,
        8 * _ROW * n,
        obs.t,
        wall,
        *(_NO_REQUEST if p_req is None else p_req.tolist()),
        *obs.p_des.tolist(),
        *obs.p.tolist(),
        *obs.q.tolist(),
        *obs.dq.tolist(),
        *obs.clipped.tolist(),
        vented,
        late,
    )


def _arrow_table(rows: np.ndarray, faults: list[str] | np.ndarray) -> Any:
    """The Arrow table of packed rows (n, _ROW) and their faults (strings or fault codes)."""
    pa = require("pyarrow", "server")
    columns: dict[str, Any] = {"t": rows[:, 0], "t_wall": rows[:, 1]}
    for name, where in _COLUMNS.items():
        labels = DOFS if _SLICES[name] == N_DOF else MUSCLES
        for label, values in zip(labels, rows[:, where].T, strict=True):
            columns[f"{name}_{label}"] = values.astype(bool) if name == "clipped" else values
    columns["vented"] = rows[:, _VENTED].astype(bool)
    columns["late"] = rows[:, _LATE].astype(bool)
    if isinstance(faults, np.ndarray):
        names = ("", *FAULTS)
        faults = [names[k] for k in faults.tolist()]
    columns["fault"] = pa.array(faults, type=pa.string())
    return pa.table(columns)


def _with_metadata(table: Any, metadata: dict[str, Any]) -> Any:
    return table.replace_schema_metadata({METADATA_KEY: json.dumps(metadata).encode("utf-8")})


def _write_parquet_exclusive(table: Any, path: Path) -> Path:
    """Write ``table`` to ``path``, which must not exist: a temporary file linked into place."""
    pq = require("pyarrow.parquet", "server")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    try:
        os.link(tmp, path)  # fails if ``path`` exists: a log is never replaced
    finally:
        tmp.unlink()
    return path


class EpisodeLog:
    """Rows of one episode, packed into a growing float64 table, written as Parquet by :meth:`write`.

    For logs written at the end of an experiment (``pamarm excite``, whose rerun replaces its own
    files); the server streams its episodes with :class:`LogWriter` and never replaces a file.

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
        _fill(self._table, n, wall - self._start, p_req, obs, vented, False)
        self._faults.append(fault)

    def write(self, path: Path, ended: str) -> Path:
        """Write the episode to ``path`` (a temporary file renamed into place); ``ended``: why it ended."""
        pq = require("pyarrow.parquet", "server")
        table = _arrow_table(self._table[: len(self._faults)], self._faults)
        meta = {**self.metadata, "ended": ended, "periods": len(self._faults)}
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        pq.write_table(_with_metadata(table, meta), tmp)
        tmp.replace(path)
        return path


def _warm_up() -> None:
    """Write a one-row episode to memory as a stream and as Parquet: pyarrow (and the pandas it
    imports lazily on a first table) is loaded now, never by the writer thread while a realtime
    loop runs (an import there holds the interpreter lock for a second on a loaded machine)."""
    pa = require("pyarrow", "server")
    pq = require("pyarrow.parquet", "server")
    require("pyarrow.ipc", "server")
    require("pandas", "server")
    table = _arrow_table(np.zeros((1, _ROW)), np.zeros(1, dtype=np.int8))
    with pa.ipc.new_stream(pa.BufferOutputStream(), table.schema) as stream:
        stream.write_table(table)
    pq.write_table(table, pa.BufferOutputStream())


class LogWriter:
    """Writes the server's episodes into ``directory`` on a background thread (module docstring).

    The realtime loop only fills :class:`EpisodeStream` blocks and hands them over without
    waiting; this thread writes them. :attr:`logs` lists the finished ``.parquet`` files.

    Args:
        directory: an existing, writable folder.
        max_blocks: most blocks waiting; a block beyond it is dropped and counted.
    """

    def __init__(self, directory: Path, max_blocks: int = QUEUE_BLOCKS) -> None:
        _warm_up()
        self.directory = Path(directory)
        self.max_blocks = max_blocks
        self.logs: list[Path] = []
        self.rows_dropped = 0
        self._queue: queue.Queue[tuple[Any, ...]] = queue.Queue()
        self._blocks = 0
        self._thread = threading.Thread(target=self._run, name="pamarm-log-writer", daemon=True)
        self._thread.start()

    def episode(self, name: str, metadata: dict[str, Any]) -> EpisodeStream:
        """A new episode streamed to ``NAME.arrows`` (created at its first block), then ``NAME.parquet``."""
        return EpisodeStream(self, name, metadata)

    def close(self) -> list[Path]:
        """Write everything handed over, stop the thread; the finished logs."""
        self._queue.put(("stop",))
        self._thread.join()
        return self.logs

    def _put_rows(self, stream: EpisodeStream, rows: np.ndarray, faults: np.ndarray) -> bool:
        if self._blocks >= self.max_blocks:
            self.rows_dropped += len(rows)
            return False
        self._blocks += 1
        self._queue.put(("rows", stream.name, stream.metadata, rows, faults))
        return True

    def _put_close(self, stream: EpisodeStream, metadata: dict[str, Any], keep: bool) -> None:
        self._queue.put(("close", stream.name, metadata, keep))

    def _run(self) -> None:
        open_streams: dict[str, tuple[Any, Any, Path]] = {}
        while True:
            item = self._queue.get()
            try:
                if item[0] == "stop":
                    return
                if item[0] == "rows":
                    self._blocks -= 1
                    _, name, metadata, rows, faults = item
                    if name not in open_streams:
                        open_streams[name] = self._open(name, metadata)
                    writer, sink, _ = open_streams[name]
                    writer.write_table(_arrow_table(rows, faults))
                    sink.flush()
                else:
                    _, name, metadata, keep = item
                    self._finish(name, open_streams.pop(name, None), metadata, keep)
            except Exception as err:  # a failed write must not stop the writer; the log says what
                _log.error(
                    "episode log %s: %s: %s", item[1] if len(item) > 1 else "", type(err).__name__, err
                )

    def _open(self, name: str, metadata: dict[str, Any]) -> tuple[Any, Any, Path]:
        pa = require("pyarrow", "server")
        path = self.directory / (name + STREAM_SUFFIX)
        sink = open(path, "xb", buffering=0)  # noqa: SIM115 (closed in _finish); unbuffered: blocks reach the OS
        schema = _arrow_table(np.empty((0, _ROW)), []).schema
        schema = schema.with_metadata({METADATA_KEY: json.dumps({**metadata, "ended": None}).encode()})
        return pa.ipc.new_stream(sink, schema), sink, path

    def _finish(
        self, name: str, stream: tuple[Any, Any, Path] | None, metadata: dict[str, Any], keep: bool
    ) -> None:
        if stream is None:
            return
        writer, sink, path = stream
        writer.close()
        sink.close()
        if keep:
            frame_table, _ = _read_stream(path)
            meta = {**metadata, "periods": frame_table.num_rows}
            final = _write_parquet_exclusive(_with_metadata(frame_table, meta), path.with_suffix(LOG_SUFFIX))
            self.logs.append(final)
            _log.debug("wrote %s (%d periods, ended: %s)", final, frame_table.num_rows, metadata.get("ended"))
        path.unlink()


class EpisodeStream:
    """One episode's rows on their way to a :class:`LogWriter` (filled on the realtime loop).

    :meth:`record` writes into a preallocated block and hands it over when it is full, when its
    first row is :data:`FLUSH_S` old, or at a fault (a vent by the server). Nothing is handed
    over before the first commanded period, and an episode without one is never written.
    """

    def __init__(self, writer: LogWriter | None, name: str, metadata: dict[str, Any]) -> None:
        self.name = name
        self.metadata = dict(metadata)
        self.rows = 0
        self.commanded = 0
        self.rows_dropped = 0
        self._writer = writer
        self._start = time.perf_counter()
        self._block = np.empty((BLOCK_ROWS, _ROW))
        self._faults = np.zeros(BLOCK_ROWS, dtype=np.int8)
        self._n = 0
        self._first_wall = 0.0

    def __len__(self) -> int:
        return self.rows

    def record(
        self,
        wall: float,
        p_req: np.ndarray | None,
        obs: Observation,
        vented: bool,
        fault: str,
        late: bool = False,
        commanded: bool = False,
    ) -> None:
        """One period: wall time (``time.perf_counter``, s), the request (or None), the result, whether
        it held the last command (``late``) and whether a client's command made it (``commanded``)."""
        n = self._n
        if n == 0:
            self._first_wall = wall
        _fill(self._block, n, wall - self._start, p_req, obs, vented, late)
        self._faults[n] = _FAULT_CODES[fault]
        self._n, self.rows = n + 1, self.rows + 1
        self.commanded += commanded
        if self._n == BLOCK_ROWS or fault or wall - self._first_wall >= FLUSH_S:
            self.flush()

    def flush(self) -> None:
        """Hand the rows recorded so far to the writer (once the episode has a commanded period)."""
        if self._n == 0 or (self.commanded == 0 and self._n < BLOCK_ROWS):
            return
        rows, faults = self._block[: self._n].copy(), self._faults[: self._n].copy()
        if self._writer is not None and not self._writer._put_rows(self, rows, faults):
            if not self.rows_dropped:
                _log.warning(
                    "episode log %s: the writer is behind; rows dropped (counted in rows_dropped)", self.name
                )
            self.rows_dropped += self._n
        self._n = 0

    def due(self, now: float) -> bool:
        """True when the oldest waiting row is :data:`FLUSH_S` old (``now``: ``time.perf_counter``)."""
        return self._n > 0 and now - self._first_wall >= FLUSH_S

    def close(self, ended: str, counters: dict[str, Any]) -> None:
        """End the episode (``ended``: why); ``counters`` join the metadata of the finished file."""
        keep = self.commanded > 0
        if keep:
            self.flush()
        meta = {**self.metadata, **counters, "ended": ended, "rows_dropped": self.rows_dropped}
        if self._writer is not None:
            self._writer._put_close(self, meta, keep)


def _read_stream(path: Path) -> tuple[Any, bool]:
    """``(table, complete)`` of an Arrow IPC stream: every complete block, also of a truncated file."""
    pa = require("pyarrow", "server")
    with pa.OSFile(str(path), "rb") as source:
        reader = pa.ipc.open_stream(source)
        batches, complete = [], True
        while True:
            try:
                batches.append(reader.read_next_batch())
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError):  # the writer died inside a block
                complete = False
                break
        return pa.Table.from_batches(batches, schema=reader.schema), complete


REQUIRED_COLUMNS = (
    "t",
    "t_wall",
    *(f"{name}_{label}" for name in _SLICES for label in (DOFS if _SLICES[name] == N_DOF else MUSCLES)),
    "vented",
    "fault",
)
"""Columns every episode log has (``late`` is optional: logs before it lack it)."""


def load(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """``(pandas.DataFrame, metadata)`` of an episode log: a ``.parquet`` file, or the ``.arrows``
    stream of an episode still being written or left by a killed server (metadata ``ended`` None).

    Raises:
        LogError: the file is missing, a folder, unreadable, not a pamarm episode log, or lacks a
            column or has one of the wrong type.
    """
    pq = require("pyarrow.parquet", "server")
    pa = require("pyarrow", "server")
    require("pandas", "server")
    path = Path(path)
    if path.is_dir():
        raise LogError(f"episode log {str(path)!r} is a folder; give one of its .parquet files")
    if not path.is_file():
        raise LogError(f"episode log {str(path)!r} does not exist")
    try:
        if path.suffix == STREAM_SUFFIX:
            table, _ = _read_stream(path)
        else:
            table = pq.read_table(path)
    except Exception as err:  # pyarrow raises several types for a corrupt file
        kind = "Arrow IPC stream" if path.suffix == STREAM_SUFFIX else "Parquet file"
        raise LogError(f"episode log {str(path)!r} is not a readable {kind}: {err}") from err
    raw = (table.schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise LogError(f"{str(path)!r} is a Parquet file without pamarm episode metadata (key 'pamarm')")
    try:
        metadata = json.loads(raw)
    except json.JSONDecodeError as err:
        raise LogError(f"{str(path)!r}: the episode metadata is not valid JSON: {err}") from err
    if not isinstance(metadata, dict):
        raise LogError(
            f"{str(path)!r}: the episode metadata must be a JSON object, got a {type(metadata).__name__}"
        )
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise LogError(f"{str(path)!r} is not a complete episode log: missing column(s) {', '.join(missing)}")
    checks = {"float": pa.types.is_floating, "bool": pa.types.is_boolean, "string": pa.types.is_string}
    for name in REQUIRED_COLUMNS:
        expected = (
            "string"
            if name == "fault"
            else "bool"
            if name == "vented" or name.startswith("clipped_")
            else "float"
        )
        kind = table.schema.field(name).type
        if not checks[expected](kind):
            raise LogError(f"{str(path)!r}: column {name} must be of type {expected}, got {kind}")
    return table.to_pandas(), metadata


def _finite(value: float) -> float | None:
    """``value``, or None where it is NaN or infinite (JSON has no NaN)."""
    return value if math.isfinite(value) else None


def summary(path: str | Path) -> dict[str, Any]:
    """A short description of one episode log: size, duration, faults, late periods, clipping, ranges
    per DoF (numbers that are not finite are None)."""
    frame, metadata = load(path)
    faults = frame["fault"][frame["fault"] != ""]
    first_fault = None
    if len(faults):
        k = int(faults.index[0])
        first_fault = {"fault": str(faults.iloc[0]), "t": _finite(float(frame["t"].iloc[k])), "row": k}
    q = {d: frame[f"q_{d}"].to_numpy() for d in DOFS}
    ended = metadata.get("ended")
    return {
        "path": str(path),
        "backend": metadata.get("backend"),
        "mode": metadata.get("mode"),
        "seed": metadata.get("seed"),
        "arm_config_hash": metadata.get("arm_config_hash"),
        "code_version": metadata.get("code_version"),
        "ended": ended if ended is not None else "incomplete (the server stopped while writing it)",
        "periods": len(frame),
        "duration_s": _finite(float(frame["t"].iloc[-1] - frame["t"].iloc[0])) if len(frame) else 0.0,
        "vented_periods": int(frame["vented"].sum()),
        "late_periods": int(frame["late"].sum()) if "late" in frame else None,
        "clipped_periods": int(frame[[f"clipped_{m}" for m in MUSCLES]].any(axis=1).sum()),
        "first_fault": first_fault,
        "faults": {
            name: int((frame["fault"] == name).sum()) for name in FAULTS if (frame["fault"] == name).any()
        },
        "q_range_deg": {
            d: [_finite(float(np.rad2deg(np.nanmin(v)))), _finite(float(np.rad2deg(np.nanmax(v))))]
            for d, v in q.items()
            if v.size and not np.isnan(v).all()
        },
    }
