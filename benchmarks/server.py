"""Robot-server speed: round trips, overhead over the transport, realtime jitter, episode rate.

Every figure comes from the same run, over loopback TCP (127.0.0.1):

* ``raw_rtt_p50_ms``: a bare pyzmq DEALER/ROUTER echo (another process) of frames of the
  protocol's sizes (an 80-byte STEP, a 280-byte OBS reply): the transport's floor;
* ``inprocess_step_ms``: one control period of the in-process :class:`SimulatedArm` (mean);
* ``rtt_p50_ms``, ``rtt_p99_ms``: ``RemoteArm.step`` against ``pamarm serve --mode lockstep``
  (target p99 <= 1 ms);
* ``rtt_overhead`` = ``rtt_p50_ms / (raw_rtt_p50_ms + inprocess_step_ms)`` (target <= 1.5);
* ``jitter_p99_ms``: realtime mode, p99 of ``|period - dt|`` over the wall-clock times of the
  server's ticks in the episode log (target <= 1 ms on an idle machine);
* ``lockstep_episodes_per_s``, ``inprocess_episodes_per_s``: hitting-motion rollouts under
  ``θ_man`` through the server and in process; ``lockstep_ratio`` their quotient (target >= 0.3).

``load_average_1min`` says how busy the machine was; ``--rt-priority N`` adds
``jitter_p99_ms_rt_priority``, the same measurement with the server under ``SCHED_FIFO``
(``pamarm serve --rt-priority N``). ``--quick`` runs few samples (for tests).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pamarm.control.controller import PIDFF
from pamarm.control.params import load_control_config
from pamarm.control.rollout import rollout
from pamarm.robot import protocol as wire
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.backend import build_simulated_arm
from pamarm.robot.log import load
from pamarm.robot.remote import RemoteArm

STARTUP_S = 120.0
ECHO = """
import sys, zmq
s = zmq.Context().socket(zmq.ROUTER)
s.bind(sys.argv[1])
reply = bytes(int(sys.argv[2]))
while True:
    identity, frame = s.recv_multipart()
    if frame == b"stop":
        break
    s.send_multipart([identity, reply])
"""


def free_address() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"


def raw_rtt_ms(n: int) -> np.ndarray:
    """Round trips of a bare echo with the STEP / OBS frame sizes, ms."""
    import zmq

    address = free_address()
    reply_size = wire.HEADER_SIZE + 8 * wire.OBS_SIZE
    echo = subprocess.Popen([sys.executable, "-c", ECHO, address, str(reply_size)])
    sock = zmq.Context.instance().socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    try:
        sock.connect(address)
        frame = bytes(wire.HEADER_SIZE + 8 * 8)
        sock.send(frame)
        if not sock.poll(int(1e3 * STARTUP_S)):
            raise RuntimeError("the echo process did not answer")
        sock.recv()
        times = np.empty(n)
        for k in range(n):
            start = time.perf_counter()
            sock.send(frame)
            sock.recv()
            times[k] = time.perf_counter() - start
        sock.send(b"stop")
        echo.wait(timeout=30)
        return 1e3 * times
    finally:
        sock.close()
        if echo.poll() is None:
            echo.kill()
            echo.wait()


def start_server(*args: str) -> tuple[str, subprocess.Popen]:
    address = free_address()
    command = [sys.executable, "-m", "pamarm.cli", "serve", "--address", address, *args]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with RemoteArm(address, timeout_s=STARTUP_S):
        pass
    return address, process


def stop_server(process: subprocess.Popen) -> None:
    process.terminate()
    try:
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def step_times_ms(robot, n: int) -> np.ndarray:
    """Times of ``n`` steps with mid-range pressures on a reset robot, ms."""
    robot.reset(seed=0)
    p = (robot.p_min + robot.p_max) / 2
    times = np.empty(n)
    for k in range(n):
        start = time.perf_counter()
        robot.step(p)
        times[k] = time.perf_counter() - start
    return 1e3 * times


def episodes_per_s(robot, n: int) -> float:
    """Hitting-motion rollouts under ``θ_man`` per second."""
    control = load_control_config()
    reference = control.hitting.reference(robot.dt)
    start = time.perf_counter()
    for k in range(n):
        robot.reset(seed=k)
        rollout(robot, PIDFF(control.manual.array(), robot.dt), reference, monitor=control.safety.monitor())
    return n / (time.perf_counter() - start)


def jitter_ms(periods: int, rt_priority: int | None) -> np.ndarray:
    """``|period - dt|`` of the server's ticks in a realtime episode (from its log: every row after
    the reset's, commanded or held), ms."""
    priority = () if rt_priority is None else ("--rt-priority", str(rt_priority))
    with tempfile.TemporaryDirectory() as log_dir:
        args = ("--mode", "realtime", "--log-dir", log_dir, "--watchdog-s", "1", *priority)
        address, process = start_server(*args)
        try:
            with RemoteArm(address, timeout_s=10) as remote:
                remote.reset(seed=0)
                p = (remote.p_min + remote.p_max) / 2
                for _ in range(periods):
                    remote.step(p)
        finally:
            stop_server(process)
        (path,) = sorted(Path(log_dir).glob("*.parquet"))
        frame, metadata = load(path)
    wall = frame["t_wall"].to_numpy()[1:]
    return 1e3 * np.abs(np.diff(wall) - metadata["dt"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="few samples (for tests)")
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="SCHED_FIFO priority of the realtime server (default none)",
    )
    args = parser.parse_args()
    n_steps, n_episodes, n_periods = (200, 1, 100) if args.quick else (3000, 5, 1000)

    raw = raw_rtt_ms(n_steps)
    arm = build_simulated_arm(load_arm_config(), 0)
    step_times_ms(arm, 50)
    inprocess = float(step_times_ms(arm, n_steps).mean())
    inprocess_eps = episodes_per_s(arm, n_episodes)
    address, process = start_server("--mode", "lockstep")
    try:
        with RemoteArm(address, timeout_s=10) as remote:
            step_times_ms(remote, 50)
            rtt = step_times_ms(remote, n_steps)
            lockstep_eps = episodes_per_s(remote, n_episodes)
    finally:
        stop_server(process)
    jitter = jitter_ms(n_periods, None)
    jitter_rt = None if args.rt_priority is None else jitter_ms(n_periods, args.rt_priority)

    raw_p50, rtt_p50 = float(np.median(raw)), float(np.median(rtt))
    result = {
        "raw_rtt_p50_ms": raw_p50,
        "inprocess_step_ms": inprocess,
        "rtt_p50_ms": rtt_p50,
        "rtt_p99_ms": float(np.percentile(rtt, 99)),
        "rtt_overhead": rtt_p50 / (raw_p50 + inprocess),
        "jitter_p99_ms": float(np.percentile(jitter, 99)),
        "jitter_max_ms": float(jitter.max()),
        "jitter_p99_ms_rt_priority": None if jitter_rt is None else float(np.percentile(jitter_rt, 99)),
        "lockstep_episodes_per_s": lockstep_eps,
        "inprocess_episodes_per_s": inprocess_eps,
        "lockstep_ratio": lockstep_eps / inprocess_eps,
        "steps": n_steps,
        "episodes": n_episodes,
        "realtime_periods": n_periods,
        "rt_priority": args.rt_priority,
        "load_average_1min": os.getloadavg()[0],
    }
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value:.4g}" if isinstance(value, float) else f"{key}: {value}")


if __name__ == "__main__":
    main()
