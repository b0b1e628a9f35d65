"""Recorded ball flights: the loader of ``{"ob": [[x, y, z, vx, vy, vz], ...]}`` files, with a time axis.

The recordings hold no time stamps (``docs/ball.md``, Time axis). The time between two samples is
read from the horizontal displacement against the tracker's reported horizontal velocity::

    dt_i = (p_{i+1} - p_i)_xy . vbar_xy / |vbar_xy|^2,   vbar = (vm_i + vm_{i+1}) / 2

where ``vm`` is the running median over ``recording.velocity_window`` samples of the reported
velocity (stretches of up to six samples report about twice the speed), horizontal because the
reported vertical velocity is smoothed across the table bounce. The
intervals cluster at whole multiples of a tick ``tau`` (about 5.4 ms, half the vision system's
10.8 ms period): each interval is rounded to ``n_i = round(dt_i / tau)`` ticks and ``tau`` is
re-estimated by least squares, ``tau = sum(dt_i n_i) / sum(n_i^2)``, twice. An interval of zero
ticks is a near-duplicate sample (the later one is dropped); two ticks are one period; three or
more are late or dropped samples. The whole axis is then scaled by ``recording.time_scale``,
which ``pamarm ball-fit`` fits so that the fall matches gravity under the full flight model.

A sample whose reported speed is beyond ``recording.max_speed`` or whose position is farther than
``recording.max_jump`` from the line through its neighbours is dropped and flagged (file, sample,
reason); a file that is not this format, too short, or with too many flagged samples is refused
with a :class:`RecordingError` naming the file (and the sample), never a traceback.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pamarm.world.config import RecordingConfig


class RecordingError(ValueError):
    """A recorded flight was refused; the message names the file (and the sample) and the reason."""


@dataclass(frozen=True)
class Flag:
    """A sample dropped from a flight: its index in the file and why."""

    sample: int
    reason: str


@dataclass(frozen=True)
class Flight:
    """One recorded flight on its reconstructed time axis.

    Attributes:
        path: the file.
        launcher: the launcher position (the name of the file's folder).
        t: shape ``(n,)``, s from the first kept sample, strictly increasing.
        position: shape ``(n, 3)``, m.
        velocity: shape ``(n, 3)``, m/s, as the recording's tracker reported it.
        sample: shape ``(n,)``, each kept sample's index in the file.
        tick: the tick ``tau`` of this file's time axis (after ``time_scale``), s.
        flags: the samples dropped as non-physical.
        duplicates: how many near-duplicate samples were merged away.
    """

    path: Path
    launcher: str
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    sample: np.ndarray
    tick: float
    flags: tuple[Flag, ...]
    duplicates: int

    @property
    def name(self) -> str:
        return f"{self.launcher}/{self.path.name}"


def _read_samples(path: Path) -> np.ndarray:
    try:
        data = json.loads(path.read_text())
    except OSError as err:
        raise RecordingError(f"{path}: cannot read: {err.strerror or err}") from err
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RecordingError(f"{path}: not a JSON file: {err}") from err
    if not isinstance(data, dict) or "ob" not in data:
        raise RecordingError(f'{path}: not a recorded flight: expected a JSON object with the key "ob"')
    rows = data["ob"]
    if not isinstance(rows, list):
        raise RecordingError(f'{path}: "ob" is not a list of samples')
    for i, row in enumerate(rows):
        ok = isinstance(row, list) and len(row) == 6
        if not ok or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row):
            raise RecordingError(f"{path}: sample {i}: expected [x, y, z, vx, vy, vz] numbers, got {row!r}")
    samples = np.array(rows, dtype=float).reshape(-1, 6)
    bad = np.flatnonzero(~np.isfinite(samples).all(axis=1))
    if bad.size:
        raise RecordingError(f"{path}: sample {bad[0]}: not a finite number: {samples[bad[0]].tolist()}")
    return samples


def _ticks(dt: np.ndarray, guess: float) -> tuple[np.ndarray, float]:
    """Intervals ``dt`` (s) as whole ticks and the tick, s, by the least-squares rounding above."""
    tick = guess
    for _ in range(3):
        n = np.maximum(np.rint(dt / tick), 0.0)
        used = n > 0
        tick = float(np.dot(dt[used], n[used]) / np.dot(n[used], n[used]))
    return np.maximum(np.rint(dt / tick), 0.0).astype(int), tick


def bounces(z: np.ndarray, depth: float) -> np.ndarray:
    """The samples at a bounce, ``z`` (n,) m: a lowest sample (the first of a near-duplicate pair)
    that the samples two away on either side lie more than ``depth`` m above."""
    i = np.arange(2, len(z) - 2)
    low = (z[i] <= z[i - 1]) & (z[i] <= z[i + 1]) & (z[i - 2] - z[i] > depth) & (z[i + 2] - z[i] > depth)
    first = low & ~np.concatenate([[False], low[:-1]])
    return i[first]


def _intervals(samples: np.ndarray, window: int, depth: float) -> np.ndarray:
    """``dt_i``, s, of the module docstring; ``samples`` shape ``(n, 6)``, result ``(n - 1,)``.

    The running median does not reach across a bounce (:func:`bounces`, ``depth`` m): the
    horizontal speed drops there by a quarter, which would shorten the intervals after it.
    """
    half = window // 2
    v = samples[:, 3:5]
    edges = [0, *bounces(samples[:, 2], depth).tolist(), len(v) - 1]
    segment = np.searchsorted(edges[1:-1], np.arange(len(v)), side="right")
    vm = np.empty_like(v)
    for i in range(len(v)):
        lo, hi = edges[segment[i]], edges[segment[i] + 1]
        vm[i] = np.median(v[max(lo, i - half) : min(hi, i + half) + 1], axis=0)
    dp = np.diff(samples[:, :2], axis=0)
    vbar = 0.5 * (vm[1:] + vm[:-1])
    return np.einsum("ij,ij->i", dp, vbar) / np.maximum(np.einsum("ij,ij->i", vbar, vbar), 1e-12)


def load_flight(path: str | Path, config: RecordingConfig | None = None) -> Flight:
    """Load one recorded flight, its time axis reconstructed and non-physical samples flagged.

    Raises:
        RecordingError: the file is unreadable, not this format, too short or mostly non-physical.
    """
    config = config or RecordingConfig()
    path = Path(path)
    samples = _read_samples(path)
    if len(samples) < config.min_samples:
        raise RecordingError(
            f"{path}: {len(samples)} samples, fewer than recording.min_samples = {config.min_samples}"
        )
    flags: list[Flag] = []
    index = np.arange(len(samples))
    speed = np.linalg.norm(samples[:, 3:], axis=1)
    for i in np.flatnonzero(speed > config.max_speed):
        flags.append(
            Flag(int(i), f"reported speed {speed[i]:.1f} m/s beyond recording.max_speed {config.max_speed}")
        )
    keep = speed <= config.max_speed
    samples, index = samples[keep], index[keep]
    if len(samples) < 3:
        raise RecordingError(f"{path}: {len(flags)} of {len(keep)} samples beyond recording.max_speed")
    ticks, tick = _ticks(_intervals(samples, config.velocity_window, config.bounce_depth), config.tick_guess)
    distinct = np.concatenate([[True], ticks > 0])
    duplicates = int(np.count_nonzero(~distinct))
    samples, index = samples[distinct], index[distinct]
    t = np.concatenate([[0.0], np.cumsum(ticks[ticks > 0])]) * tick
    # a jump: a position far from the line through its two neighbours
    while len(samples) >= 3:
        w = ((t[1:-1] - t[:-2]) / (t[2:] - t[:-2]))[:, None]
        off = np.linalg.norm(samples[1:-1, :3] - (1 - w) * samples[:-2, :3] - w * samples[2:, :3], axis=1)
        worst = int(np.argmax(off))
        if off[worst] <= config.max_jump:
            break
        i = worst + 1
        flags.append(
            Flag(int(index[i]), f"jump of {off[worst]:.3f} m beyond recording.max_jump {config.max_jump}")
        )
        samples, index, t = np.delete(samples, i, 0), np.delete(index, i), np.delete(t, i)
    total = len(keep)
    if len(flags) > config.max_flagged * total or len(samples) < config.min_samples:
        first = min(flags, key=lambda f: f.sample) if flags else None
        where = f"; first at sample {first.sample}: {first.reason}" if first else ""
        raise RecordingError(f"{path}: {len(flags)} of {total} samples non-physical{where}")
    # the speed implied by the positions on this time axis
    step = np.linalg.norm(np.diff(samples[:, :3], axis=0), axis=1) / np.diff(t)
    fast = np.flatnonzero(step > config.max_speed)
    if fast.size:
        i = int(index[fast[0] + 1])
        raise RecordingError(
            f"{path}: sample {i}: moved at {step[fast[0]]:.1f} m/s, "
            f"beyond recording.max_speed {config.max_speed}"
        )
    scale = config.time_scale
    return Flight(
        path=path,
        launcher=path.parent.name,
        t=t * scale,
        position=samples[:, :3].copy(),
        velocity=samples[:, 3:].copy(),
        sample=index,
        tick=tick * scale,
        flags=tuple(sorted(flags, key=lambda f: f.sample)),
        duplicates=duplicates,
    )


def _json_files(folder: Path) -> list[Path]:
    """The ``*.json`` files under ``folder``, symbolic links to folders followed (each real folder once:
    ``Path.rglob`` before Python 3.13 does not enter linked folders)."""
    seen: set[str] = set()
    found: list[Path] = []
    for root, dirs, names in os.walk(folder, followlinks=True):
        real = os.path.realpath(root)
        if real in seen:
            dirs.clear()
            continue
        seen.add(real)
        found += [Path(root) / n for n in names if n.endswith(".json")]
    return sorted(found)


def flight_files(paths: list[str | Path]) -> list[Path]:
    """The ``*.json`` files of ``paths`` (files, or folders searched recursively, links followed), sorted.

    Raises:
        RecordingError: a path does not exist, or holds no ``*.json`` file.
    """
    files: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            found = _json_files(path)
            if not found:
                raise RecordingError(f"{path}: no recorded flights (*.json) in this folder")
            files.extend(found)
        elif path.is_file():
            files.append(path)
        else:
            raise RecordingError(f"{path}: no such file or folder")
    return sorted(set(files))


def load_flights(
    paths: list[str | Path], config: RecordingConfig | None = None
) -> tuple[list[Flight], list[tuple[Path, str]]]:
    """Load every flight under ``paths``: ``(flights, refused)``, ``refused`` as ``(file, reason)``."""
    flights, refused = [], []
    for path in flight_files(paths):
        try:
            flights.append(load_flight(path, config))
        except RecordingError as err:
            refused.append((path, str(err)))
    return flights, refused


def crossing(flight: Flight, plane_y: float) -> tuple[float, np.ndarray] | None:
    """When and where the recorded ball first crosses ``y = plane_y`` going toward -y: ``(t, position)``.

    Linear interpolation between the two samples around the plane; ``None`` if the recording ends
    before it.
    """
    y = flight.position[:, 1]
    below = np.flatnonzero((y[:-1] > plane_y) & (y[1:] <= plane_y))
    if below.size == 0:
        return None
    i = int(below[0])
    w = (y[i] - plane_y) / (y[i] - y[i + 1])
    if not math.isfinite(w):
        return None
    t = (1 - w) * flight.t[i] + w * flight.t[i + 1]
    return float(t), (1 - w) * flight.position[i] + w * flight.position[i + 1]
