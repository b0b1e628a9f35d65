"""The robot server's same-host fast path: ``shm://NAME``, shared memory and a futex.

The server creates the segment ``/dev/shm/pamarm-NAME``: a 64-byte header, then :data:`SLOTS`
client slots, each a 64-byte slot header, a request area (:data:`REQUEST_MAX` bytes) and a
reply area (:data:`REPLY_MAX`). Messages are the frames of :mod:`pamarm.robot.protocol`,
unchanged; only the carriage differs from ZeroMQ's.

========  ====  ==============================================================
where     type  field
========  ====  ==============================================================
header 0  4s    magic ``PAMS``
header 4  u32   layout version (1)
header 8  u32   doorbell: every client adds one after writing a request (futex)
header 12 u32   the server's process id
slot 0    u32   request counter: the client adds one after writing a request
slot 4    u32   request length, bytes
slot 8    u32   reply counter: the server adds one after writing a reply (futex)
slot 12   u32   reply length, bytes
slot 16   8s    the id of the client holding the slot (random, written on claim)
========  ====  ==============================================================

A client claims a free slot by holding ``flock`` on its file ``/dev/shm/pamarm-NAME.slotK``
for its life; the kernel drops the lock when the client's process ends, however it ends, which
is how the server sees a client gone (its :meth:`ShmServer.connected`). One writer per counter
(request: the slot's client; reply: the server), written after the data it announces: on
x86-64's ordered stores a reader that sees a new count sees the data; a reader copies the data
and checks that the count did not move meanwhile (a late writer, after a timeout), else reads
again. Each side waits for the other in two stages: it spins on the counter for at most
``spin_s`` (calling ``sched_yield`` between looks, so another runnable process on that core goes
first), then sleeps in ``FUTEX_WAIT`` on it; every writer calls ``FUTEX_WAKE`` after its count
(one system call, no wake-up when nobody sleeps). The spin bounds the CPU a waiting side burns
to ``spin_s`` per message. Linux on x86-64 only.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import mmap
import os
import platform
import struct
import sys
import time
from pathlib import Path

from pamarm.robot import protocol as wire

ROOT = Path("/dev/shm")
SLOTS = 4
"""Clients that can be connected at once (one holds the arm, the others are refused ``BUSY``)."""
REQUEST_MAX = wire.HEADER_SIZE + 8 * 8 * wire.BURST_MAX
"""Largest request: a ``BURST`` of :data:`~pamarm.robot.protocol.BURST_MAX` commands, bytes."""
REPLY_MAX = wire.HEADER_SIZE + 8 * wire.OBS_SIZE * wire.BURST_MAX
"""Largest reply: the ``OBSN`` of the largest burst, bytes (``TEXT`` and ``ERROR`` are far smaller)."""
MAGIC = b"PAMS"
LAYOUT = 1
HEADER_SIZE = SLOT_HEADER = 64
SLOT_SIZE = SLOT_HEADER + REQUEST_MAX + REPLY_MAX
SEGMENT_SIZE = HEADER_SIZE + SLOTS * SLOT_SIZE
DOORBELL = 8 // 4
"""Index of the doorbell among the segment's u32 words."""
REQ, REQ_LEN, REP, REP_LEN = 0, 1, 2, 3
"""Indices of a slot's counters among its u32 words."""
SPIN_S = 0.0005
"""Default spin before sleeping on the futex, s (a lockstep step's reply comes in about 0.1 ms)."""
CLAIM_S = 0.1
"""How long a client retries a claim that failed only because the server was checking the slot, s."""
_SYS_FUTEX = 202
_FUTEX_WAIT, _FUTEX_WAKE = 0, 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc = ctypes.CDLL(None, use_errno=True) if sys.platform == "linux" else None


def check_name(address: str) -> str:
    """The NAME of a ``shm://NAME`` endpoint (:func:`~pamarm.robot.protocol.check_endpoint`'s rule)."""
    return wire.check_endpoint(address)[len("shm://") :]


def _supported(address: str) -> None:
    if sys.platform != "linux" or platform.machine() not in ("x86_64", "AMD64") or not ROOT.is_dir():
        raise OSError(
            f"address {address!r}: shm:// needs Linux on x86-64 with /dev/shm "
            f"(this is {sys.platform} on {platform.machine()}); use ipc://PATH or tcp://"
        )


def futex_wait(address: int, expected: int, timeout_s: float) -> None:
    """Sleep while the u32 at ``address`` holds ``expected``, at most ``timeout_s`` (or until woken)."""
    ts = _Timespec(int(timeout_s), int(1e9 * (timeout_s % 1.0)))
    _libc.syscall(
        ctypes.c_long(_SYS_FUTEX),
        ctypes.c_void_p(address),
        ctypes.c_int(_FUTEX_WAIT),
        ctypes.c_uint32(expected),
        ctypes.byref(ts),
    )


def futex_wake(address: int) -> None:
    """Wake every sleeper on the u32 at ``address``."""
    _libc.syscall(
        ctypes.c_long(_SYS_FUTEX),
        ctypes.c_void_p(address),
        ctypes.c_int(_FUTEX_WAKE),
        ctypes.c_int(2**31 - 1),
    )


class _Segment:
    """A mapping of the segment: its u32 words, bytes and base address."""

    def __init__(self, fd: int) -> None:
        self.map = mmap.mmap(fd, SEGMENT_SIZE)
        self.bytes = memoryview(self.map)
        self.words = self.bytes.cast("I")
        self._anchor = ctypes.c_char.from_buffer(self.map)
        self.base = ctypes.addressof(self._anchor)

    def slot(self, k: int) -> tuple[int, int]:
        """``(byte offset, u32 index)`` of slot ``k``'s header."""
        offset = HEADER_SIZE + k * SLOT_SIZE
        return offset, offset // 4

    def close(self) -> None:
        del self._anchor
        self.words.release()
        self.bytes.release()
        self.map.close()


def _read(segment: _Segment, counter: int, length: int, offset: int) -> tuple[int, bytes]:
    """``(count, data)`` of an area whose writer announces it by the u32 ``counter`` (seqlock read)."""
    words = segment.words
    while True:
        count = words[counter]
        data = segment.bytes[offset : offset + words[length]].tobytes()
        if words[counter] == count:
            return count, data


def _wait(segment: _Segment, index: int, seen: int, deadline: float, spin_s: float) -> bool:
    """Wait until the u32 ``index`` differs from ``seen`` or ``deadline`` (perf_counter s) passes:
    spin up to ``spin_s``, then sleep on the futex. True when it changed."""
    words = segment.words
    now = time.perf_counter()
    spin_end = min(deadline, now + spin_s)
    while now < spin_end:
        if words[index] != seen:
            return True
        os.sched_yield()
        now = time.perf_counter()
    address = segment.base + 4 * index
    while words[index] == seen:
        remaining = deadline - time.perf_counter()
        if remaining <= 0.0:
            return False
        futex_wait(address, seen, remaining)
    return True


def _files(name: str) -> tuple[Path, Path, list[Path]]:
    """The segment, the server's lock file and the slots' lock files of ``shm://name``."""
    segment = ROOT / f"pamarm-{name}"
    return segment, ROOT / f"pamarm-{name}.lock", [ROOT / f"pamarm-{name}.slot{k}" for k in range(SLOTS)]


class ShmServer:
    """The server's end of ``shm://NAME`` (the transport of :class:`pamarm.robot.server.RobotServer`).

    Creating it takes the name (``/dev/shm/pamarm-NAME.lock``, held with ``flock`` for its life;
    a segment left by a killed server is replaced) and creates a fresh segment and slot files;
    :meth:`close` removes them all.

    Raises:
        OSError: not Linux on x86-64; :class:`~pamarm.robot.transport.AddressInUseError` when a
            live server holds the name.
    """

    def __init__(self, address: str, spin_s: float = SPIN_S, in_use: type[OSError] = OSError) -> None:
        _supported(address)
        name = check_name(address)
        self.spin_s = spin_s
        path, lock_path, slot_paths = _files(name)
        self._paths = [path, *slot_paths, lock_path]
        while True:  # the lock file a stopping server removes is not the name's: take the one in place
            self._lock = open(lock_path, "ab")  # noqa: SIM115 (held until close)
            try:
                fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                self._lock.close()
                raise in_use(
                    errno.EADDRINUSE,
                    f"address {address!r}: another robot server is serving there "
                    "(stop it or choose another name)",
                ) from None
            try:
                if os.stat(lock_path).st_ino == os.fstat(self._lock.fileno()).st_ino:
                    break
            except FileNotFoundError:
                pass
            self._lock.close()
        for stale in self._paths[:-1]:  # all but the lock file
            stale.unlink(missing_ok=True)
        self._slot_fds = [os.open(p, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600) for p in slot_paths]
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.ftruncate(fd, SEGMENT_SIZE)
            self._segment = _Segment(fd)
        finally:
            os.close(fd)
        s = self._segment
        struct.pack_into("<4sIII", s.bytes, 0, MAGIC, LAYOUT, 0, os.getpid())
        self._slots = [s.slot(k) for k in range(SLOTS)]
        self._seen = [0] * SLOTS

    def receive(self, timeout_s: float) -> tuple[bytes, bytes] | None:
        """The next request as ``(identity, frame)``, waiting up to ``timeout_s`` (spinning the first
        ``spin_s`` of it, then on the doorbell's futex); None when none came."""
        s = self._segment
        words = s.words
        deadline = time.perf_counter() + timeout_s
        spin_end = time.perf_counter() + min(self.spin_s, timeout_s)
        while True:
            bell = words[DOORBELL]
            for k, (offset, index) in enumerate(self._slots):
                if words[index + REQ] != self._seen[k]:
                    count, frame = _read(s, index + REQ, index + REQ_LEN, offset + SLOT_HEADER)
                    self._seen[k] = count
                    return bytes([k]) + s.bytes[offset + 16 : offset + 24].tobytes(), frame
            now = time.perf_counter()
            if now >= deadline:
                return None
            if now < spin_end:
                os.sched_yield()
            else:
                futex_wait(s.base + 4 * DOORBELL, bell, deadline - now)

    def send(self, identity: bytes, reply: bytes | bytearray) -> None:
        """Write ``reply`` into the slot of ``identity`` (dropped if that client has gone) and wake it."""
        k = identity[0]
        s = self._segment
        offset, index = self._slots[k]
        if s.bytes[offset + 16 : offset + 24] != identity[1:]:  # another client claimed the slot since
            return
        start = offset + SLOT_HEADER + REQUEST_MAX
        s.bytes[start : start + len(reply)] = reply
        s.words[index + REP_LEN] = len(reply)
        s.words[index + REP] = (s.words[index + REP] + 1) & 0xFFFFFFFF
        futex_wake(s.base + 4 * (index + REP))

    def take(self, identity: bytes) -> None:
        """``identity`` now holds the arm (nothing to record: its slot's lock says whether it is there)."""

    def connected(self, identity: bytes) -> bool:
        """Whether the client ``identity`` still holds its slot (its process lives and has not closed)."""
        k = identity[0]
        offset = self._slots[k][0]
        if self._segment.bytes[offset + 16 : offset + 24].tobytes() != identity[1:]:
            return False
        try:
            fcntl.flock(self._slot_fds[k], fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(self._slot_fds[k], fcntl.LOCK_UN)
        return False

    def close(self) -> None:
        """Remove the segment, the slot files and the lock file, then release the name."""
        for path in self._paths:
            path.unlink(missing_ok=True)
        self._segment.close()
        for fd in self._slot_fds:
            os.close(fd)
        self._lock.close()


class ShmChannel:
    """A client's end of ``shm://NAME``: one claimed slot.

    Waits up to ``timeout_s`` for the server's segment to appear (a server still starting).

    Raises:
        OSError: not Linux on x86-64.
        ConnectionError: no server at NAME within ``timeout_s``, or every slot taken.
    """

    def __init__(self, address: str, timeout_s: float, spin_s: float = SPIN_S) -> None:
        _supported(address)
        name = check_name(address)
        self.spin_s = spin_s
        path, _, slot_paths = _files(name)
        deadline = time.perf_counter() + timeout_s
        self._segment: _Segment | None = None
        self._slot_fd = -1
        while True:
            try:
                fd = os.open(path, os.O_RDWR)
            except FileNotFoundError:
                fd = -1
            if fd >= 0:
                try:
                    if os.fstat(fd).st_size == SEGMENT_SIZE and self._claim(slot_paths, deadline):
                        self._segment = _Segment(fd)
                        break
                finally:
                    os.close(fd)
            if time.perf_counter() >= deadline:
                raise ConnectionError(
                    f"no robot server at {address} within {timeout_s} s (is `pamarm serve` running there, "
                    f"and are fewer than {SLOTS} clients connected?)"
                )
            time.sleep(0.01)
        s = self._segment
        offset, index = s.slot(self._slot)
        s.bytes[offset + 16 : offset + 24] = os.urandom(8)
        self._index = index
        self._request_at = offset + SLOT_HEADER
        self._reply_at = self._request_at + REQUEST_MAX
        self._seen = s.words[index + REP]

    def _claim(self, slot_paths: list[Path], deadline: float) -> bool:
        """Lock a free slot's file (retrying for :data:`CLAIM_S` while the server checks one)."""
        end = min(deadline, time.perf_counter() + CLAIM_S)
        while True:
            for k, slot_path in enumerate(slot_paths):
                try:
                    fd = os.open(slot_path, os.O_RDWR)
                except FileNotFoundError:
                    return False
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    os.close(fd)
                    continue
                self._slot, self._slot_fd = k, fd
                return True
            if time.perf_counter() >= end:
                return False
            time.sleep(0.001)

    @property
    def closed(self) -> bool:
        return self._segment is None

    def send(self, frame: bytes | bytearray) -> None:
        """Write a request into the slot and ring the server's doorbell."""
        s = self._segment
        if len(frame) > REQUEST_MAX:
            raise ValueError(f"a request of {len(frame)} bytes exceeds the {REQUEST_MAX} of shm://")
        words, index = s.words, self._index
        s.bytes[self._request_at : self._request_at + len(frame)] = frame
        words[index + REQ_LEN] = len(frame)
        words[index + REQ] = (words[index + REQ] + 1) & 0xFFFFFFFF
        words[DOORBELL] = (words[DOORBELL] + 1) & 0xFFFFFFFF
        futex_wake(s.base + 4 * DOORBELL)

    def receive(self, timeout_s: float) -> bytes | None:
        """The server's next reply, waiting up to ``timeout_s``; None when none came."""
        s = self._segment
        index = self._index
        if not _wait(s, index + REP, self._seen, time.perf_counter() + timeout_s, self.spin_s):
            return None
        self._seen, reply = _read(s, index + REP, index + REP_LEN, self._reply_at)
        return reply

    def close(self) -> None:
        """Leave the slot (the server sees the client gone) and unmap the segment."""
        if self._segment is None:
            return
        self._segment.close()
        self._segment = None
        os.close(self._slot_fd)
