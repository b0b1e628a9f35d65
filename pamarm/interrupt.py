"""One interrupt path for every command: Ctrl-C (or SIGTERM) is recorded, and honoured at safe points.

Python's default Ctrl-C raises ``KeyboardInterrupt`` at whatever bytecode runs next, which may be
Python code called back from C: numba's compile and cache callbacks (llvmlite calls them through
ctypes, which swallows the exception or leaves numba's cache half-built), a pybind11 callback
(which aborts the process), a worker pool's feeder thread. :func:`install` replaces that for the
command line:

* **Recorded, never raised into arbitrary code.** SIGINT and SIGTERM set a flag (:func:`requested`)
  and nothing else. The loops call :func:`check` at *safe points* (before each rollout, between
  trials, ILC iterations, a pool's jobs, a study's seeds, identification replays; a worker pool
  waits in slices of :data:`POLL_S`), which raises :class:`Interrupted` there; the command's
  ``finally`` blocks stop what it started, and ``pamarm`` prints one line and exits 130.
* **Within** :data:`GRACE_S` **wherever it lands.** A watchdog thread reads the signal from
  :func:`signal.set_wakeup_fd` (written by the C-level handler, so it wakes even while the main
  thread is inside a compiled call or a numba compile). If no safe point was reached
  :data:`GRACE_S` after the signal, or at a second Ctrl-C, it forces the exit: it terminates this
  process's children, prints the same line and ends the process with status 130 (``os._exit``).
  A forced exit loses only the trial in progress: trial stores commit each trial before the next
  starts, and numba writes its cache files atomically.
* **Children leave the interrupt to their parent.** Ctrl-C in a terminal reaches the whole
  process group. Processes started inside :func:`shielded` inherit SIGINT ignored from their very
  start (an ignored disposition survives ``exec``; a blocked mask does not), and pool initializers
  and Ray actors call :func:`ignore_in_child`; the parent terminates and joins them.
* **A command may handle its signals itself** (``pamarm serve`` vents and writes its log): while
  its own SIGINT handler is installed, the watchdog leaves the signals to it.

Test hook: the environment variable :data:`HOOK_ENV` = ``POINT:FLAG_FILE`` (read once, at import,
and inherited by child processes) makes the first process that reaches :func:`hook` at ``POINT``
send SIGINT to its process group, as a terminal would; ``FLAG_FILE`` is created with
``O_EXCL`` so it fires once across processes, and tells the test it fired. Points:
:data:`HOOK_POINTS`; ``compile`` fires inside llvmlite's object-cache callback of the first
function numba compiles (set ``NUMBA_CACHE_DIR`` to an empty folder so one is compiled).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterator

GRACE_S = 0.8
"""Seconds a recorded interrupt waits for a safe point before the exit is forced (a hitting rollout
takes ~0.1 s on a loaded machine; the watchdog itself may wait for the GIL behind a long C call)."""
POLL_S = 0.05
"""Seconds between the checks of a process that waits on workers."""
SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that interrupt a command."""
EXIT_INTERRUPTED = 130
"""Exit status of an interrupted command (128 + SIGINT)."""
HOOK_ENV = "PAMARM_INTERRUPT_AT"
"""Environment variable of the test hook (module docstring)."""
HOOK_POINTS = (
    "compile",
    "rollout",
    "trial",
    "iteration",
    "job",
    "pool-task",
    "child-start",
    "stage",
    "checkpoint",
)
"""Where the test hook can fire: inside a numba compile, at the start of a rollout, after a tuning
trial is stored, after an ILC iteration is stored, before an in-process job of a worker pool, in a
pool worker's job, in a child process's start-up, after a stage of ``pamarm adapt`` is kept, after a
checkpoint of a learning run is written (``benchmarks/returns_ppo.py``)."""
JOIN_S = 0.5
"""Seconds a forced exit waits for each terminated child."""


class Interrupted(KeyboardInterrupt):
    """The command was interrupted (SIGINT or SIGTERM) and stopped at a safe point."""


class _State:
    """The one interrupt state of this process (set by :func:`install`)."""

    def __init__(self) -> None:
        self.requested = threading.Event()
        self.prog = "pamarm"
        self.installed = False
        self.announced = False
        self.lock = threading.Lock()


_STATE = _State()


def requested() -> bool:
    """True once SIGINT or SIGTERM arrived while :func:`install` was active."""
    return _STATE.requested.is_set()


def check() -> None:
    """A safe point: raise :class:`Interrupted` if an interrupt was recorded (else nothing)."""
    if _STATE.requested.is_set():
        raise Interrupted(_STATE.prog)


def wait_until(ready: Callable[[], bool], poll_s: float = POLL_S) -> None:
    """Return when ``ready()`` (called every ``poll_s`` s, which may block that long) is true; a safe point.

    ``ready`` is e.g. ``lambda: conn.poll(POLL_S)``: it waits up to ``poll_s`` itself.
    """
    while not ready():
        check()


def announce(prog: str | None = None, forced: bool = False) -> None:
    """Print ``PROG: interrupted`` on stderr, once per process (the normal and the forced exit share it).

    ``forced``: written to file descriptor 2 directly (from the watchdog, whatever holds ``sys.stderr``).
    """
    with _STATE.lock:
        if _STATE.announced:
            return
        _STATE.announced = True
    line = f"{prog or _STATE.prog}: interrupted\n"
    with contextlib.suppress(OSError, ValueError):  # stderr closed (its reader gone): exit all the same
        if forced:
            os.write(2, line.encode())
        else:
            sys.stderr.write(line)
            sys.stderr.flush()


def _open_bars() -> bool:
    """True if a tqdm bar is drawn on stderr and not closed (its line has no newline yet)."""
    tqdm = sys.modules.get("tqdm")
    return tqdm is not None and any(not getattr(bar, "disable", True) for bar in list(tqdm.tqdm._instances))


def terminate_children(join_s: float = JOIN_S) -> None:
    """Terminate (SIGTERM) and join every child process multiprocessing started here."""
    children = multiprocessing.active_children()
    for child in children:
        with contextlib.suppress(OSError):
            child.terminate()
    for child in children:
        child.join(join_s)
        if child.is_alive():
            with contextlib.suppress(OSError):
                child.kill()
            child.join(join_s)


def force_exit() -> None:
    """End the process now: children terminated, the one line printed, status 130."""
    try:
        terminate_children()
        if _open_bars():
            os.write(2, b"\n")
        announce(forced=True)
    finally:
        os._exit(EXIT_INTERRUPTED)


def exit_now(code: int) -> None:
    """End this process with ``code`` after its ``atexit`` handlers, without tearing its modules down.

    Python's own teardown of torch, numba and MuJoCo takes seconds on a loaded machine; an
    interrupted command has stopped what it started already, so only the ``atexit`` handlers
    (multiprocessing's, which unlink semaphores; logging's flush) still matter. Calls
    ``atexit._run_exitfuncs`` (CPython's, all versions this project supports). SIGINT is ignored
    meanwhile, so a second Ctrl-C cannot raise in a handler.
    """
    import atexit

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    atexit._run_exitfuncs()
    os._exit(code)


def _record(signum: int, frame: object) -> None:
    """The Python-level handler: record only (the watchdog counts the signals)."""
    _STATE.requested.set()


def _watch(reader: socket.socket, done: threading.Event) -> None:
    """The watchdog: a first signal starts the grace period; a second one, or its end, forces the exit."""
    reader.settimeout(None)
    while True:
        try:
            data = reader.recv(64)
        except OSError:
            return
        if done.is_set() or not data:
            return
        if signal.getsignal(signal.SIGINT) is not _record:
            continue  # a command that handles its signals itself meanwhile (`pamarm serve`)
        _STATE.requested.set()
        if len(data) > 1:
            force_exit()
        break
    reader.settimeout(GRACE_S)
    with contextlib.suppress(OSError):  # TimeoutError (an OSError): the grace period ended
        reader.recv(64)
    if not done.is_set():
        force_exit()


@contextlib.contextmanager
def install(prog: str = "pamarm") -> Iterator[_State]:
    """Record SIGINT and SIGTERM for the duration (module docstring); the state's ``prog`` names the line.

    Only from the main thread; outside it (or nested) this is a no-op and Python's default stays.
    """
    if threading.current_thread() is not threading.main_thread() or _STATE.installed:
        yield _STATE
        return
    reader, writer = socket.socketpair()
    writer.setblocking(False)
    done = threading.Event()
    previous = {sig: signal.signal(sig, _record) for sig in SIGNALS}
    old_fd = signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    watchdog = threading.Thread(target=_watch, args=(reader, done), name="pamarm-interrupt", daemon=True)
    _STATE.prog, _STATE.installed, _STATE.announced = prog, True, False
    watchdog.start()
    try:
        yield _STATE
    finally:
        done.set()
        signal.set_wakeup_fd(old_fd)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        with contextlib.suppress(OSError):
            writer.send(b"\0")  # wake the watchdog so it sees `done`
        watchdog.join(1.0)
        reader.close()
        writer.close()
        _STATE.installed = False
        _STATE.requested.clear()


@contextlib.contextmanager
def shielded() -> Iterator[None]:
    """Processes started inside ignore SIGINT from their start; a no-op outside the main thread.

    SIGINT is ignored here only while they start (an ignored disposition is inherited across
    ``exec``); it is blocked in this thread meanwhile, so a Ctrl-C of that moment stays pending
    and is handled when the block ends (Linux keeps a blocked signal even if it is ignored).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def ignore_in_child() -> None:
    """In a worker or child process: leave SIGINT to the parent (which stops this process)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


# --------------------------------------------------------------------------- test hook


def _hook_setting() -> tuple[str, str] | None:
    text = os.environ.get(HOOK_ENV)
    if not text:
        return None
    point, _, flag = text.partition(":")
    if point not in HOOK_POINTS or not flag:
        raise ValueError(
            f"{HOOK_ENV} must be POINT:FLAG_FILE with POINT one of {list(HOOK_POINTS)}, got {text!r}"
        )
    return point, flag


_HOOK = _hook_setting()


def hook(point: str) -> None:
    """The test hook at ``point``: SIGINT to this process group, the first time any process gets here."""
    if _HOOK is None or _HOOK[0] != point:
        return
    try:
        os.close(os.open(_HOOK[1], os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return
    os.killpg(os.getpgid(0), signal.SIGINT)


def _arm_hook() -> None:
    """For the ``compile`` point: fire inside llvmlite's object-cache callback (called through ctypes).

    Wraps the notify function numba hands to ``llvmlite.binding.ExecutionEngine.set_object_cache``
    (llvmlite 0.4x-0.5x), which llvmlite's ctypes callback calls for every object compiled; armed
    when this module is imported (before numba builds its engine, in every process of the command),
    and only with the test hook set.
    """
    if _HOOK is None or _HOOK[0] != "compile":
        return
    from llvmlite.binding.executionengine import ExecutionEngine

    set_object_cache = ExecutionEngine.set_object_cache

    def wrapped(
        self: object, notify_func: Callable | None = None, getbuffer_func: Callable | None = None
    ) -> None:
        def notify(module: object, buf: object) -> None:
            hook("compile")
            notify_func(module, buf)  # type: ignore[misc]

        set_object_cache(self, None if notify_func is None else notify, getbuffer_func)

    ExecutionEngine.set_object_cache = wrapped  # type: ignore[method-assign]


_arm_hook()
