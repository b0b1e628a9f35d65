"""Ctrl-C at each place of each long command: status 130, one line, nothing left, the run resumes.

The interrupt is delivered by the test hook of :mod:`pamarm.interrupt` (``PAMARM_INTERRUPT_AT``):
the first process of the command's group to reach the named point sends SIGINT to the whole
group, as a terminal does, so each test interrupts the same place on every run (no timer).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pamarm import cli, interrupt
from pamarm.config import DEFAULTS
from pamarm.experiments.common import RUN_MARKER
from pamarm.learning.store import DB_NAME, TrialStore

pytestmark = pytest.mark.heavy

REPO = Path(__file__).resolve().parents[1]
STOP_S = 2.0
"""The target: from the signal to the end of the command (and of every process it started), s."""
RUN_S = 120.0
"""The bound on one interrupted command (start-up on a loaded machine included), s."""


@dataclasses.dataclass(frozen=True)
class Outcome:
    code: int
    err: str
    stop_s: float  # from the hook's signal to the end of the process group
    group_left: bool

    @property
    def lines(self) -> list[str]:
        """stderr's lines without the progress bars (tqdm redraws with carriage returns)."""
        return [
            line for line in self.err.replace("\r", "\n").splitlines() if line.strip() and "|" not in line
        ]


def _group_alive(group: int) -> bool:
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return False
    return True


def _terminal_sigint() -> None:
    """Ctrl-C as in a terminal: a SIGINT ignored or blocked in this pytest worker is not inherited."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def resumed(*argv: str, capsys: pytest.CaptureFixture[str]) -> dict:
    """``pamarm ARGV`` run to its end in this process (the resume is not about the process: the
    interrupt was), status 0; its ``--json`` object."""
    capsys.readouterr()
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


def pamarm(*argv: str, cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``pamarm ARGV`` to its end (no hook), in its own process group."""
    return subprocess.run(
        [sys.executable, "-m", "pamarm", *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=RUN_S,
        env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})},
        process_group=0,
        preexec_fn=_terminal_sigint,
        check=False,
    )


def interrupted(point: str, *argv: str, cwd: Path, env: dict[str, str] | None = None) -> Outcome:
    """``pamarm ARGV`` with SIGINT sent to its process group from ``point`` (the hook must fire)."""
    flag = cwd / f"interrupt-{point}.fired"
    flag.unlink(missing_ok=True)
    environment = {
        **os.environ,
        "PYTHONPATH": str(REPO),
        interrupt.HOOK_ENV: f"{point}:{flag}",
        **(env or {}),
    }
    proc = subprocess.Popen(
        [sys.executable, "-m", "pamarm", *argv],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=environment,
        process_group=0,
        preexec_fn=_terminal_sigint,
    )
    try:
        _, err = proc.communicate(timeout=RUN_S)  # stderr closes when the last process of the group ends
        ended = time.time()
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert flag.exists(), f"the hook at {point!r} never fired: {err}"
    deadline = time.monotonic() + 5.0  # the group ends with its last process: a bounded wait, not a sleep
    while _group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.01)
    return Outcome(
        code=proc.returncode,
        err=err,
        stop_s=ended - flag.stat().st_mtime,
        group_left=_group_alive(proc.pid),
    )


def assert_clean(outcome: Outcome, command: str) -> None:
    """Status 130, the one line last (after logs only), within STOP_S, no process or semaphore left.

    Semaphores: every ``sem.mp-*`` a process of the command makes is registered with its resource
    tracker (a process of the group), which unlinks whatever is still registered when the command
    ends and then warns about "leaked semaphore objects"; the tracker ending normally (the group is
    gone, nothing was killed) without that warning is the exact check. (A diff of ``/dev/shm``
    is not: other processes of the machine make and drop semaphores meanwhile.)
    """
    assert outcome.code == 130, outcome.err
    assert "Traceback" not in outcome.err and "Exception ignored" not in outcome.err, outcome.err
    assert "leaked" not in outcome.err and "Error" not in outcome.err, outcome.err
    assert outcome.lines[-1] == f"pamarm {command}: interrupted", outcome.err
    assert outcome.err.count("interrupted") == 1, outcome.err
    assert all(line.startswith(("INFO ", "WARNING ")) for line in outcome.lines[:-1]), outcome.err
    assert not outcome.group_left, "a process of the command outlived it"
    assert outcome.stop_s < STOP_S, f"stopped {outcome.stop_s:.2f} s after the signal"


def trials_in(run_dir: Path) -> int:
    with sqlite3.connect(f"{(run_dir / DB_NAME).as_uri()}?mode=ro", uri=True) as db:
        return int(db.execute("SELECT COUNT(*) FROM trials").fetchone()[0])


def assert_writable(run_dir: Path) -> None:
    """The run's store opens for writing: intact, and no writer lock is held."""
    with TrialStore.open(run_dir):
        pass


def empty_numba_cache(point: str, tmp_path: Path) -> dict[str, str]:
    """For the ``compile`` point: an empty numba cache, so that the command compiles (else none)."""
    if point != "compile":
        return {}
    (tmp_path / "numba-cache").mkdir()
    return {"NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}


# --------------------------------------------------------------------------- tune


def test_tune_interrupted_in_a_rollout_keeps_that_trial_and_stops_before_the_next(tmp_path: Path) -> None:
    run = tmp_path / "run"
    outcome = interrupted("rollout", "tune", "--iterations", "2", "--out", str(run), cwd=tmp_path)
    assert_clean(outcome, "tune")
    # The rollout under way ends and its trial is stored, unless it outlasts interrupt.GRACE_S (a
    # numba cache load on a loaded machine) and the exit is forced first; the next trial never starts.
    assert trials_in(run) <= 1
    assert_writable(run)


def test_tune_interrupted_inside_a_numba_compile_stops_cleanly_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """SIGINT inside llvmlite's ctypes cache callback: nothing is raised there; the exit is forced in time."""
    run = tmp_path / "run"
    env = empty_numba_cache("compile", tmp_path)
    outcome = interrupted("compile", "tune", "--iterations", "1", "--out", str(run), cwd=tmp_path, env=env)
    assert_clean(outcome, "tune")
    assert trials_in(run) == 0
    assert resumed("--json", "tune", "--resume", str(run), capsys=capsys)["iterations"] == 1
    assert trials_in(run) == 4


def test_a_tune_run_interrupted_before_its_store_resumes_from_the_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / RUN_MARKER).write_text("tune\n")  # what an interrupt between --out's claim and the store leaves
    assert cli.main(["--json", "tune", "--resume", str(run), "--iterations", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["iterations"] == 1 and trials_in(run) == 4
    assert cli.main(["tune", "--out", str(run), "--iterations", "1"]) == 2  # it holds a run now: resume it
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--resume {run}" in err
    other = tmp_path / "other"
    other.mkdir()
    (other / RUN_MARKER).write_text("ilc\n")
    assert cli.main(["tune", "--resume", str(other)]) == 2
    assert "not a tuning run" in capsys.readouterr().err


# --------------------------------------------------------------------------- reproduce


@pytest.mark.parametrize("point", ["child-start", "trial", "compile"])
def test_reproduce_interrupted_stops_the_tuning_and_the_process_beside_it(point: str, tmp_path: Path) -> None:
    """Ctrl-C to the whole process group, as from a terminal: status 130 in one line, the process
    beside the tuning (and the pool's resource tracker) gone with it; ``trial`` interrupts after the
    tuning's first stored trial."""
    out = tmp_path / "rep"
    argv = ("reproduce", "--iterations", "2", "--out", str(out))
    outcome = interrupted(point, *argv, cwd=tmp_path, env=empty_numba_cache(point, tmp_path))
    assert_clean(outcome, "reproduce")
    if (out / "tune" / DB_NAME).exists():
        assert_writable(out / "tune")  # reproduce resumes this run


# --------------------------------------------------------------------------- study


@pytest.mark.parametrize(
    ("point", "workers"), [("pool-task", "2"), ("child-start", "2"), ("compile", "2"), ("trial", "1")]
)
def test_study_interrupted_stops_its_workers_and_resumes(
    point: str, workers: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "st"
    argv = ("study", "--seeds", "0-1", "--iterations", "1", "--workers", workers, "--out", str(out))
    assert_clean(interrupted(point, *argv, cwd=tmp_path, env=empty_numba_cache(point, tmp_path)), "study")
    if point != "trial":
        return
    assert resumed("--json", *argv, capsys=capsys)["seeds"] == [0, 1]


def test_a_ray_address_that_does_not_answer_is_refused_in_seconds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    start = time.monotonic()
    out = tmp_path / "st"
    argv = ("study", "--seeds", "0", "--iterations", "1", "--backend", "ray", "--ray-address", "127.0.0.1:1")
    result = pamarm(*argv, "--out", str(out), cwd=tmp_path)
    assert result.returncode == 1 and time.monotonic() - start < 30.0
    assert result.stderr.count("\n") == 1 and "--ray-address 127.0.0.1:1" in result.stderr
    assert not out.exists()
    assert cli.main([*argv[:-1], "nohost", "--out", str(out)]) == 2  # a usage error, before Ray: in-process
    assert "HOST:PORT" in capsys.readouterr().err and not out.exists()


# --------------------------------------------------------------------------- ilc


def test_ilc_interrupted_between_iterations_stops_cleanly_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ilc"
    argv = ("ilc", "--iterations", "3", "--out", str(out))
    assert_clean(interrupted("iteration", *argv, cwd=tmp_path), "ilc")
    assert resumed("--json", *argv, capsys=capsys)["resumed_iterations"] == 1


# --------------------------------------------------------------------------- identify


@pytest.fixture(scope="module")
def episode_logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two short identification episodes of the default arm."""
    from pamarm.control.params import load_control_config
    from pamarm.experiments.excite import excite
    from pamarm.learning.identification_config import load_identification_config
    from pamarm.robot.sim import SimulatedArm

    cfg = load_identification_config()
    short = dataclasses.replace(cfg.excite, step_count=4, step_hold_s=0.3, chirp_s=1.5, sweep_s=1.0)
    out = tmp_path_factory.mktemp("logs")
    excite(SimulatedArm(), out, short, load_control_config(), ["steps", "chirp_holdout"], seed=0)
    return out


@pytest.mark.parametrize(("point", "workers"), [("job", "1"), ("pool-task", "2")])
def test_identify_interrupted_in_a_replay_stops_cleanly(
    point: str, workers: str, episode_logs: Path, tmp_path: Path
) -> None:
    small = (
        (DEFAULTS / "identification.toml").read_text().replace("noise_replicates = 8", "noise_replicates = 2")
    )
    (tmp_path / "small.toml").write_text(small)
    argv = ("identify", str(episode_logs), "--params", "muscle.neutral_contraction[1]", "--workers", workers)
    argv += ("--identification-config", str(tmp_path / "small.toml"), "--out", str(tmp_path / "id"))
    assert_clean(interrupted(point, *argv, cwd=tmp_path), "identify")
