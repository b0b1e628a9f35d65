"""The robot server: one :class:`~pamarm.robot.backend.Backend` behind a ZeroMQ socket.

One client at a time holds the arm; another is refused until the holder closes (``BYE``) or
has been silent for ``lease_s`` (in realtime mode the silent holder is then released, its
episode closed; in lockstep mode, where nothing moves between requests, only when another
client asks). Messages follow :mod:`pamarm.robot.protocol`. Two modes:

* ``lockstep`` (simulation): every ``STEP`` advances the backend by exactly one period and is
  answered at once; the backend never moves between requests, so a remote rollout equals an
  in-process one bit for bit.
* ``realtime``: the server ticks every ``dt`` against the wall clock (sleep, then spin the last
  ``spin_s`` on ``time.perf_counter``). At each tick it applies the command that arrived during
  the period and answers it with the resulting observation. If no valid command arrived for
  ``watchdog_s`` (default one period) during an episode, the **watchdog** vents the arm (every
  muscle at ``p_min``) and latches a fault: the next ``STEP`` gets a ``FAULT`` error, a ``RESET``
  clears it. A client that closes, dies or falls silent is vented the same way.

Safety in both modes: requests that do not parse, carry NaN/inf or the wrong number of values
get an ``ERROR`` reply naming the problem and change nothing; pressures outside the limits are
clipped and flagged; a joint within ``limit_margin_deg`` of its hard limit vents the arm and
latches a ``joint_limit`` fault; an exception from the backend is reported (``BACKEND``) and
vents. ``stop()`` (SIGINT/SIGTERM in ``pamarm serve``) vents, writes the open episode's log and
returns. Episode logs: :mod:`pamarm.robot.log`, one file per episode (reset to reset).
"""

from __future__ import annotations

import dataclasses
import datetime
import gc
import ipaddress
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.errors import require
from pamarm.provenance import code_version
from pamarm.robot import protocol as wire
from pamarm.robot.backend import Backend
from pamarm.robot.interface import Observation, check_pressures
from pamarm.robot.log import EpisodeLog
from pamarm.robot.protocol import ErrorCode, Kind, ProtocolError

log = logging.getLogger(__name__)

MODES = ("lockstep", "realtime")
DEFAULT_ADDRESS = "tcp://127.0.0.1:5555"
LOOPBACK_NAMES = ("localhost",)
IDLE_POLL_MS = 20
"""Lockstep: how often the loop wakes without traffic to check for a stop request, ms."""
DRAIN_MAX = 64
"""Most requests handled in one go, so a flood of messages cannot hold up a realtime tick."""


@dataclass(frozen=True)
class ServerConfig:
    """Settings of :class:`RobotServer`.

    Attributes:
        address: ZeroMQ endpoint to bind, ``tcp://HOST:PORT`` or ``ipc://PATH``.
        mode: ``"lockstep"`` or ``"realtime"``.
        watchdog_s: realtime: longest time without a valid command before the vent, s;
            None = one control period.
        limit_margin_deg: a joint this close to its hard limit vents the arm, deg (>= 0).
        lease_s: a client silent this long loses the arm to the next one, s (> 0).
        spin_s: realtime: the last part of each period waited by spinning instead of sleeping, s.
        log_dir: folder for the episode logs; None writes none.
        allow_remote: allow binding a non-loopback address.
        rt_priority: realtime: run the serving process under ``SCHED_FIFO`` at this priority
            (1..99; needs ``CAP_SYS_NICE``); None keeps the normal scheduler.
    """

    address: str = DEFAULT_ADDRESS
    mode: str = "lockstep"
    watchdog_s: float | None = None
    limit_margin_deg: float = 2.0
    lease_s: float = 5.0
    spin_s: float = 0.001
    log_dir: Path | None = None
    allow_remote: bool = False
    rt_priority: int | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.rt_priority is not None and not (
            isinstance(self.rt_priority, int) and 1 <= self.rt_priority <= 99
        ):
            raise ValueError(f"rt_priority must be an integer in [1, 99] or None, got {self.rt_priority!r}")
        for name, lo in (("limit_margin_deg", 0.0), ("spin_s", 0.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= lo):
                raise ValueError(f"{name} must be finite and >= {lo}, got {value!r}")
        for name in ("watchdog_s", "lease_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0 s, got {value!r}")
        check_address(self.address, self.allow_remote)


def check_address(address: str, allow_remote: bool) -> None:
    """Refuse an endpoint that is not ``tcp://HOST:PORT`` / ``ipc://PATH``, or not loopback unless allowed."""
    if address.startswith("ipc://") and len(address) > len("ipc://"):
        return
    if not address.startswith("tcp://") or ":" not in address[len("tcp://") :]:
        raise ValueError(f"address must be tcp://HOST:PORT or ipc://PATH, got {address!r}")
    host, _, port = address[len("tcp://") :].rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"address port must be an integer in [1, 65535], got {port!r} in {address!r}")
    host = host.strip("[]")
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host in LOOPBACK_NAMES
    if not loopback and not allow_remote:
        raise ValueError(
            f"address {address!r} is not a loopback address; binding it exposes the arm to the network, "
            "so it must be asked for explicitly (--allow-remote)"
        )


@dataclass
class _Pending:
    """A command waiting for the next realtime tick."""

    identity: bytes
    seq: int
    p_req: np.ndarray | None
    p_cmd: np.ndarray
    clipped: np.ndarray
    vent: bool


class RobotServer:
    """Serve ``backend`` on ``config.address`` until :meth:`stop` (see the module docstring).

    Args:
        backend: the arm.
        config: the server's settings.
    """

    def __init__(self, backend: Backend, config: ServerConfig) -> None:
        if config.mode == "lockstep" and not backend.simulated:
            raise ValueError(f"mode 'lockstep' needs a simulated backend; {backend.name!r} runs in real time")
        self.backend = backend
        self.config = config
        self.dt = float(backend.dt)
        self.watchdog_s = self.dt if config.watchdog_s is None else float(config.watchdog_s)
        self._watchdog_periods = max(1, round(self.watchdog_s / self.dt))
        margin = math.radians(config.limit_margin_deg)
        self._q_bounds = list(
            zip((backend.q_min + margin).tolist(), (backend.q_max - margin).tolist(), strict=True)
        )
        self._vent_obs_clipped = np.zeros(backend.p_min.shape, dtype=bool)
        self._code_version = code_version()
        self._started = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%S")
        self._stop = False
        self.owner: bytes | None = None
        self._last_seen = 0.0
        self.fault = ""
        self._fault_message = ""
        self.episode: EpisodeLog | None = None
        self.episodes = 0
        self.logs: list[Path] = []
        self._pending: _Pending | None = None
        self._held = backend.p_min.copy()
        self._missed = 0
        self._next_tick = 0.0
        self._obs_out = wire.ObservationBuffer()
        zmq = require("zmq", "server")
        self._zmq = zmq
        self._context = zmq.Context()
        self._socket = self._context.socket(zmq.ROUTER)
        self._socket.setsockopt(zmq.LINGER, 0)
        try:
            self._socket.bind(config.address)
        except zmq.ZMQError as err:
            self._socket.close()
            self._context.term()
            raise ValueError(
                f"address {config.address!r}: cannot bind the robot server there ({err}; "
                "is another one running?)"
            ) from err

    def stop(self) -> None:
        """Ask the serve loop to vent, write the open log and return (safe from a signal handler)."""
        self._stop = True

    def serve(self) -> dict[str, Any]:
        """Serve until :meth:`stop`; returns ``{"episodes", "logs", "mode", "address"}``."""
        log.info(
            "serving %s backend on %s (%s mode)", self.backend.name, self.config.address, self.config.mode
        )
        try:
            if self.config.mode == "realtime":
                self._serve_realtime()
            else:
                self._serve_lockstep()
        finally:
            self._shutdown()
        return {
            "episodes": self.episodes,
            "logs": [str(p) for p in self.logs],
            "mode": self.config.mode,
            "address": self.config.address,
        }

    # ------------------------------------------------------------------ loops

    def _serve_lockstep(self) -> None:
        while not self._stop:
            if self._socket.poll(IDLE_POLL_MS):
                self._drain()

    def _serve_realtime(self) -> None:
        if self.config.rt_priority is not None:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.config.rt_priority))
            except (OSError, AttributeError) as err:
                raise OSError(
                    f"cannot run under SCHED_FIFO priority {self.config.rt_priority} (needs Linux and "
                    f"CAP_SYS_NICE): {err}"
                ) from err
        gc.collect()
        gc.freeze()  # what exists now is never scanned again: shorter collections inside the loop
        self._next_tick = time.perf_counter() + self.dt
        while not self._stop:
            self._receive_until(self._next_tick)
            if self._stop:
                break
            now = time.perf_counter()
            if now < self._next_tick:  # a RESET moved the tick while we waited
                continue
            self._tick(now)
            self._next_tick += self.dt
            late = time.perf_counter() - self._next_tick
            if late > 0.0:
                log.warning("realtime overrun: %.1f ms behind the clock, re-phasing", 1e3 * late)
                self._next_tick = time.perf_counter() + self.dt
            self._check_lease()

    def _receive_until(self, deadline: float) -> None:
        """Handle requests until ``deadline`` (perf_counter s): sleep in poll, spin the last ``spin_s``."""
        spin = self.config.spin_s
        while not self._stop:
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                return
            wait_ms = int(1e3 * (remaining - spin))
            if self._socket.poll(wait_ms if wait_ms >= 1 else 0):
                self._drain()

    def _drain(self) -> None:
        zmq = self._zmq
        for _ in range(DRAIN_MAX):
            try:
                parts = self._socket.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return
            reply = self._handle(parts)
            if reply is not None:
                self._socket.send_multipart([parts[0], reply])

    # ------------------------------------------------------------------ requests

    def _handle(self, parts: list[bytes]) -> bytes | bytearray | None:
        identity, seq = parts[0], 0
        if len(parts) != 2:
            return wire.encode_error(
                0, ErrorCode.MALFORMED, f"expected one frame per message, got {len(parts) - 1}"
            )
        try:
            kind, code, seq, payload = wire.parse(parts[1])
            if kind not in (Kind.HELLO, Kind.RESET, Kind.STEP, Kind.VENT, Kind.BYE, Kind.DESCRIBE):
                raise ProtocolError(ErrorCode.MALFORMED, f"{kind.name} is a reply, not a request")
            busy = self._busy(identity)
            if busy:
                return wire.encode_error(seq, ErrorCode.BUSY, busy)
            if self.owner != identity:
                self._close_episode("released")
                self.owner = identity
                log.info("a client took the arm")
            self._last_seen = time.perf_counter()
            if kind == Kind.HELLO:
                return self._info(seq)
            if kind == Kind.DESCRIBE:
                description = {**self.backend.describe(), "mode": self.config.mode, "dt": self.dt}
                return wire.encode_text(seq, json.dumps(description))
            if kind == Kind.BYE:
                self._release("released")
                return self._info(seq)
            if kind == Kind.RESET:
                return self._reset(seq, code, payload)
            return self._command(identity, seq, kind, payload)
        except ProtocolError as err:
            return wire.encode_error(seq, err.code, str(err))

    def _busy(self, identity: bytes) -> str:
        if self.owner is None or self.owner == identity:
            return ""
        silent = time.perf_counter() - self._last_seen
        if silent > self.config.lease_s:
            return ""
        return (
            f"the arm is held by another client (heard from {silent:.2f} s ago); it is released when that "
            f"client closes or stays silent for {self.config.lease_s} s"
        )

    def _info(self, seq: int) -> bytes:
        b = self.backend
        return wire.encode_info(seq, b.dt, b.p_min, b.p_max, b.q_min, b.q_max)

    def _reset(self, seq: int, code: int, payload: memoryview) -> bytes | bytearray:
        seed, q0 = wire.decode_reset(code, payload)
        if seed is not None and seed < 0:
            raise ProtocolError(ErrorCode.BAD_VALUE, f"seed must be an integer >= 0, got {seed}")
        b = self.backend
        if q0 is not None and not (np.isfinite(q0).all() and (q0 >= b.q_min).all() and (q0 <= b.q_max).all()):
            raise ProtocolError(
                ErrorCode.BAD_VALUE,
                f"q0 must be 4 finite joint angles inside [{b.q_min.tolist()}, {b.q_max.tolist()}] rad, "
                f"got {q0.tolist()}",
            )
        self._close_episode("reset")
        try:
            obs = b.reset(seed=seed, q0=q0)
        except Exception as err:  # whatever the driver raises is reported, never fatal to the server
            return self._backend_failed(seq, "reset", err)
        self.fault, self._fault_message = "", ""
        self._pending, self._missed = None, 0
        self._held = b.p_min.copy()
        self._open_episode(seed, q0)
        self._record(None, obs, vented=False, fault="")
        self._next_tick = time.perf_counter() + self.dt
        return self._obs_out.encode(seq, obs)

    def _command(
        self, identity: bytes, seq: int, kind: Kind, payload: memoryview
    ) -> bytes | bytearray | None:
        b = self.backend
        if kind == Kind.VENT:
            wire.floats(payload, 0, "VENT")
            p_req, p_cmd, clipped = None, b.p_min, self._vent_obs_clipped
        else:
            n = b.p_min.size
            if len(payload) % 8 or len(payload) != 8 * n:
                if len(payload) % 8 == 0:
                    raise ProtocolError(
                        ErrorCode.BAD_VALUE,
                        f"p_des must have shape ({n},) (one pressure per muscle, bar), "
                        f"got {len(payload) // 8} values",
                    )
                wire.floats(payload, n, "STEP")
            p_req = np.frombuffer(payload, dtype=wire.F64)
            try:
                p_cmd, clipped = check_pressures(p_req, b.p_min, b.p_max)
            except ValueError as err:
                raise ProtocolError(ErrorCode.BAD_VALUE, str(err)) from None
        if self.episode is None:
            raise ProtocolError(ErrorCode.FAULT, "no episode is running: send RESET first")
        if self.fault:
            raise ProtocolError(ErrorCode.FAULT, f"{self._fault_message}; send RESET to continue")
        if self.config.mode == "lockstep":
            try:
                obs = b.vent() if kind == Kind.VENT else b.step(p_cmd)
            except Exception as err:  # reported, never fatal to the server
                return self._backend_failed(seq, "step", err)
            obs.clipped = clipped
            return self._observed(seq, p_req, obs, vented=kind == Kind.VENT)
        if self._pending is not None:
            old = self._pending
            self._socket.send_multipart(
                [
                    old.identity,
                    wire.encode_error(old.seq, ErrorCode.BAD_VALUE, "superseded by a later command"),
                ]
            )
        self._pending = _Pending(
            identity, seq, None if p_req is None else p_req.copy(), p_cmd, clipped, kind == Kind.VENT
        )
        return None

    def _observed(
        self, seq: int, p_req: np.ndarray | None, obs: Observation, vented: bool, wall: float | None = None
    ) -> bytes | bytearray:
        """Record a commanded period's observation, check the joint margin, build the reply."""
        self._record(p_req, obs, vented=vented, fault="", wall=wall)
        message = self._near_limit(obs)
        if message:
            self._vent_now("joint_limit", message)
            return wire.encode_error(seq, ErrorCode.FAULT, message)
        return self._obs_out.encode(seq, obs)

    def _near_limit(self, obs: Observation) -> str:
        """Why ``obs`` is inside the joint-limit margin, or ``""``."""
        q = np.asarray(obs.q).tolist()  # four Python comparisons beat four numpy calls per period
        near = [i for i, (x, (lo, hi)) in enumerate(zip(q, self._q_bounds, strict=True)) if not lo <= x <= hi]
        if not near:
            return ""
        i = near[0]
        lo, hi = math.degrees(self.backend.q_min[i]), math.degrees(self.backend.q_max[i])
        return (
            f"t={obs.t:.3f} s: DoF{i + 1} at {math.degrees(q[i]):.2f} deg is within "
            f"{self.config.limit_margin_deg} deg of its hard limit "
            f"[{lo:.1f}, {hi:.1f}] deg: vented"
        )

    # ------------------------------------------------------------------ realtime tick

    def _tick(self, now: float) -> None:
        pending, self._pending = self._pending, None
        running = self.episode is not None and not self.fault
        fault = ""
        if pending is not None:
            p_req, p_cmd, vented = pending.p_req, pending.p_cmd, pending.vent
            self._held, self._missed = p_cmd, 0
        elif running:
            self._missed += 1
            p_req, p_cmd, vented = None, self._held, False
            if self._missed >= self._watchdog_periods:
                fault, vented, p_cmd = "watchdog", True, self.backend.p_min
                self._latch(
                    "watchdog",
                    f"watchdog: no valid command for {self._missed} period(s) of {self.dt} s: vented",
                )
        else:
            p_req, p_cmd, vented = None, self.backend.p_min, True
        try:
            obs = self.backend.vent() if vented else self.backend.step(p_cmd)
        except Exception as err:  # reported to the waiting client, never fatal
            if pending is not None:
                self._socket.send_multipart(
                    [pending.identity, self._backend_failed(pending.seq, "step", err)]
                )
            else:
                self._backend_failed(0, "step", err)
            return
        obs.clipped = pending.clipped if pending is not None else self._vent_obs_clipped
        if pending is not None:
            reply = self._observed(pending.seq, p_req, obs, vented, wall=now)
            self._socket.send_multipart([pending.identity, reply])
            return
        self._record(None, obs, vented=vented, fault=fault, wall=now)
        message = self._near_limit(obs) if running and not fault else ""
        if message:
            self._vent_now("joint_limit", message)

    # ------------------------------------------------------------------ faults, episodes

    def _latch(self, fault: str, message: str) -> None:
        if not self.fault:
            log.warning("%s", message)
        self.fault, self._fault_message = fault, message

    def _vent_now(self, fault: str, message: str) -> None:
        """Latch ``fault`` and vent: at once in lockstep, from the next tick in realtime."""
        self._latch(fault, message)
        if self.config.mode == "realtime":
            return
        try:
            obs = self.backend.vent()
        except Exception as err:  # the vent itself failed: nothing more the server can do than report it
            log.error("vent failed: %s: %s", type(err).__name__, err)
            return
        obs.clipped = self._vent_obs_clipped
        self._record(None, obs, vented=True, fault=fault)

    def _backend_failed(self, seq: int, what: str, err: Exception) -> bytes:
        message = f"backend {self.backend.name!r} failed during {what}: {type(err).__name__}: {err}"
        self._latch("backend", message)
        if self.config.mode == "lockstep" and self.episode is not None:
            self._vent_now("backend", message)
        return wire.encode_error(seq, ErrorCode.BACKEND, message)

    def _release(self, why: str) -> None:
        """The owner is gone: vent (realtime), close its episode, free the arm."""
        if self.config.mode == "realtime" and self.episode is not None and not self.fault:
            self._latch(why, f"the client {why} the arm: vented")
            try:
                obs = self.backend.vent()
                obs.clipped = self._vent_obs_clipped
                self._record(None, obs, vented=True, fault=why)
            except Exception as err:  # reported in the log only: no client is left to tell
                log.error("vent failed: %s: %s", type(err).__name__, err)
        self._pending = None
        self._close_episode(why)
        self.owner = None

    def _check_lease(self) -> None:
        if self.owner is not None and time.perf_counter() - self._last_seen > self.config.lease_s:
            log.info("the client was silent for %.1f s: arm released", self.config.lease_s)
            self._release("released")

    def _open_episode(self, seed: int | None, q0: np.ndarray | None) -> None:
        self.episode = EpisodeLog(
            {
                **self.backend.describe(),
                "seed": seed,
                "q0": None if q0 is None else q0.tolist(),
                "mode": self.config.mode,
                "dt": self.dt,
                "episode": self.episodes,
                "started_utc": datetime.datetime.now(datetime.UTC).isoformat(),
                "code_version": self._code_version,
                "server": {
                    k: str(v) if isinstance(v, Path) else v
                    for k, v in dataclasses.asdict(self.config).items()
                }
                | {"watchdog_s": self.watchdog_s},
            }
        )
        self.episodes += 1

    def _record(
        self, p_req: np.ndarray | None, obs: Observation, vented: bool, fault: str, wall: float | None = None
    ) -> None:
        if self.episode is not None and self.config.log_dir is not None:
            self.episode.record(time.perf_counter() if wall is None else wall, p_req, obs, vented, fault)

    def _close_episode(self, ended: str) -> None:
        episode, self.episode = self.episode, None
        if episode is None or self.config.log_dir is None:
            return
        directory = Path(self.config.log_dir)
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / f"episode-{self._started}-{episode.metadata['episode']:05d}.parquet"
        self.logs.append(episode.write(path, ended))
        log.debug("wrote %s (%d periods, ended: %s)", path, len(episode), ended)

    def _shutdown(self) -> None:
        """Vent, write the open episode's log, close the socket."""
        try:
            obs = self.backend.vent()
            obs.clipped = self._vent_obs_clipped
            self._record(None, obs, vented=True, fault="shutdown")
        except Exception as err:  # shutting down anyway; the log says what happened
            log.error("vent at shutdown failed: %s: %s", type(err).__name__, err)
        self._close_episode("shutdown")
        self._socket.close()
        self._context.term()
