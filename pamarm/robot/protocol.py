"""The robot server's wire format, version 1 (see ``docs/robot-server.md``).

Every message is one ZeroMQ frame: a 16-byte little-endian header followed by a payload.

Header (``<4sBBHQ``): magic ``b"PAMA"``, protocol version (u8), message type (u8), code (u16:
request flags, or the error code of an ``ERROR`` reply), sequence number (u64; a reply repeats
its request's). Payloads are little-endian float64 arrays, except ``RESET``'s leading int64
seed and the UTF-8 text of ``TEXT`` and ``ERROR``. Nothing is pickled.

Requests and their replies:

=========  ========================================  =====================================
type       request payload                           reply
=========  ========================================  =====================================
HELLO      none                                      INFO: dt, p_min (8), p_max (8),
                                                     q_min (4), q_max (4)
RESET      int64 seed, then q0 (4) if flag HAS_Q0;   OBS
           the seed counts only with flag HAS_SEED
STEP       p_des (8), bar                            OBS
VENT       none                                      OBS
BYE        none                                      INFO (the arm is released)
DESCRIBE   none                                      TEXT: UTF-8 JSON of the backend's
                                                     description and the server's mode
=========  ========================================  =====================================

``OBS`` carries ``t, q (4), dq (4), p (8), p_des (8), clipped (8, 0.0 or 1.0)`` — 33 float64.
"""

from __future__ import annotations

import struct
from enum import IntEnum

import numpy as np

from pamarm.robot.interface import N_DOF, N_MUSCLES, Observation

MAGIC = b"PAMA"
VERSION = 1
HEADER = struct.Struct("<4sBBHQ")
HEADER_SIZE = HEADER.size
F64 = np.dtype("<f8")

HAS_SEED, HAS_Q0 = 1, 2
"""Flags of a ``RESET`` request's code."""

INFO_SIZE = 1 + 2 * N_MUSCLES + 2 * N_DOF
OBS_SIZE = 1 + 2 * N_DOF + 3 * N_MUSCLES


class Kind(IntEnum):
    """Message types."""

    HELLO = 1
    RESET = 2
    STEP = 3
    VENT = 4
    BYE = 5
    DESCRIBE = 6
    INFO = 16
    OBS = 17
    TEXT = 18
    ERROR = 32


class ErrorCode(IntEnum):
    """Codes of an ``ERROR`` reply; nothing was applied to the arm."""

    MALFORMED = 1
    """Unparseable bytes: wrong magic, short header, wrong payload length or message type."""
    VERSION = 2
    """A protocol version other than :data:`VERSION`."""
    BAD_VALUE = 3
    """A well-formed request with a bad value: NaN or inf, wrong shape, q0 outside the limits."""
    BUSY = 4
    """Another client holds the arm."""
    FAULT = 5
    """The arm was vented (watchdog, joint limit, client gone); a ``RESET`` clears it."""
    BACKEND = 6
    """The backend raised while executing the request."""


class ProtocolError(ValueError):
    """A message that does not follow this format; ``code`` says which :class:`ErrorCode`."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        super().__init__(message)
        self.code = code


def header(kind: Kind, seq: int, code: int = 0) -> bytes:
    """The 16-byte header of a message."""
    return HEADER.pack(MAGIC, VERSION, kind, code, seq)


def parse(message: bytes) -> tuple[Kind, int, int, memoryview]:
    """``(kind, code, seq, payload)`` of a message; :class:`ProtocolError` if it is not one."""
    if len(message) < HEADER_SIZE:
        raise ProtocolError(
            ErrorCode.MALFORMED,
            f"message of {len(message)} bytes is shorter than the {HEADER_SIZE}-byte header",
        )
    magic, version, kind, code, seq = HEADER.unpack_from(message)
    if magic != MAGIC:
        raise ProtocolError(ErrorCode.MALFORMED, f"bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise ProtocolError(
            ErrorCode.VERSION, f"protocol version {version} is not supported; this server speaks {VERSION}"
        )
    try:
        kind = Kind(kind)
    except ValueError:
        raise ProtocolError(ErrorCode.MALFORMED, f"unknown message type {kind}") from None
    return kind, code, seq, memoryview(message)[HEADER_SIZE:]


def floats(payload: memoryview | bytes, n: int, what: str) -> np.ndarray:
    """The payload as ``n`` float64; :class:`ProtocolError` (MALFORMED) for any other length."""
    if len(payload) != 8 * n:
        raise ProtocolError(
            ErrorCode.MALFORMED,
            f"{what} payload must be {n} float64 ({8 * n} bytes), got {len(payload)} bytes",
        )
    return np.frombuffer(payload, dtype=F64)


def encode_step(seq: int, p_des: np.ndarray) -> bytes:
    """A ``STEP`` request; ``p_des`` (8,) bar (not validated: the server does)."""
    return header(Kind.STEP, seq) + np.ascontiguousarray(p_des, dtype=F64).tobytes()


def encode_reset(seq: int, seed: int | None, q0: np.ndarray | None) -> bytes:
    """A ``RESET`` request with an optional seed (int64) and optional q0 (4,) rad."""
    code = (HAS_SEED if seed is not None else 0) | (HAS_Q0 if q0 is not None else 0)
    body = struct.pack("<q", 0 if seed is None else seed)
    if q0 is not None:
        body += np.ascontiguousarray(q0, dtype=F64).tobytes()
    return header(Kind.RESET, seq, code) + body


def decode_reset(code: int, payload: memoryview) -> tuple[int | None, np.ndarray | None]:
    """``(seed, q0)`` of a ``RESET`` request's payload."""
    n_q0 = N_DOF if code & HAS_Q0 else 0
    if len(payload) != 8 + 8 * n_q0:
        raise ProtocolError(
            ErrorCode.MALFORMED,
            f"RESET payload must be an int64 seed and {n_q0} float64 ({8 + 8 * n_q0} bytes), "
            f"got {len(payload)} bytes",
        )
    (seed,) = struct.unpack_from("<q", payload)
    q0 = np.frombuffer(payload, dtype=F64, offset=8).copy() if n_q0 else None
    return (seed if code & HAS_SEED else None), q0


def encode_info(
    seq: int, dt: float, p_min: np.ndarray, p_max: np.ndarray, q_min: np.ndarray, q_max: np.ndarray
) -> bytes:
    """An ``INFO`` reply: the robot's period (s), pressure limits (bar) and joint limits (rad)."""
    body = np.concatenate([[dt], p_min, p_max, q_min, q_max]).astype(F64)
    return header(Kind.INFO, seq) + body.tobytes()


def decode_info(payload: memoryview) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(dt, p_min, p_max, q_min, q_max)`` of an ``INFO`` reply."""
    v = floats(payload, INFO_SIZE, "INFO").copy()
    m, d = N_MUSCLES, N_DOF
    return float(v[0]), v[1 : 1 + m], v[1 + m : 1 + 2 * m], v[1 + 2 * m : 1 + 2 * m + d], v[1 + 2 * m + d :]


class ObservationBuffer:
    """A reusable ``OBS`` reply: :meth:`encode` fills one preallocated frame per observation."""

    def __init__(self) -> None:
        self.frame = bytearray(HEADER_SIZE + 8 * OBS_SIZE)
        self._values = np.frombuffer(self.frame, dtype=F64, offset=HEADER_SIZE)

    def encode(self, seq: int, obs: Observation) -> bytearray:
        """The frame holding ``obs`` as the reply to request ``seq`` (valid until the next call)."""
        HEADER.pack_into(self.frame, 0, MAGIC, VERSION, Kind.OBS, 0, seq)
        v, d, m = self._values, N_DOF, N_MUSCLES
        v[0] = obs.t
        v[1 : 1 + d] = obs.q
        v[1 + d : 1 + 2 * d] = obs.dq
        v[1 + 2 * d : 1 + 2 * d + m] = obs.p
        v[1 + 2 * d + m : 1 + 2 * d + 2 * m] = obs.p_des
        v[1 + 2 * d + 2 * m :] = obs.clipped
        return self.frame


def decode_observation(payload: memoryview) -> Observation:
    """The :class:`Observation` of an ``OBS`` reply (arrays own their memory)."""
    v = floats(payload, OBS_SIZE, "OBS").copy()
    d, m = N_DOF, N_MUSCLES
    return Observation(
        t=float(v[0]),
        q=v[1 : 1 + d],
        dq=v[1 + d : 1 + 2 * d],
        p=v[1 + 2 * d : 1 + 2 * d + m],
        p_des=v[1 + 2 * d + m : 1 + 2 * d + 2 * m],
        clipped=v[1 + 2 * d + 2 * m :] != 0.0,
    )


def encode_text(seq: int, text: str) -> bytes:
    """A ``TEXT`` reply (UTF-8)."""
    return header(Kind.TEXT, seq) + text.encode("utf-8")


def encode_error(seq: int, code: ErrorCode, message: str) -> bytes:
    """An ``ERROR`` reply: code and a UTF-8 message naming the problem."""
    return header(Kind.ERROR, seq, code) + message.encode("utf-8")
