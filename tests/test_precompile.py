"""``python -m pamarm.precompile`` leaves no compile to the suite: a fresh process that calls kernels as the
suite's tests call them finds each specialization in numba's cache wherever that kernel's cache is current.

numba's dispatcher counts, per signature, the loads from its cache (``stats.cache_hits``) and the
compiles after a cache miss (``stats.cache_misses``). A kernel whose cache index is absent or stale (its
source or a callee's edited, precompile not run since; or never run by precompile at all) is not judged:
it misses every signature, precompile or not. ``benchmarks/numba_signatures.py`` lists what the suite
compiles beyond precompile's cache.
Whether the index is current is read from numba's cache object (``Dispatcher._cache._cache_file``, the
internals :mod:`pamarm.numba_cache` reads too; numba bounded below 1 in ``pyproject.toml``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import json, sys
import numpy as np
from numba.core.dispatcher import Dispatcher
from pamarm.control.controller import PIDFF
from pamarm.control.params import load_control_config
from pamarm.control.rollout import rollout
from pamarm.control.tick import LOOP, pidff_tick
from pamarm.robot.muscle import force
from pamarm.robot.sim import SimulatedArm
from pamarm.world import ball
from pamarm.world.config import load_table_tennis_config
from pamarm.world.filter import BallFilter


def kernels():
    for name, module in list(sys.modules.items()):
        for attr, value in vars(module).items() if name.startswith("pamarm") else ():
            if isinstance(value, Dispatcher) and value.py_func.__module__ == name:
                yield f"{name}.{attr}", value


current = {name for name, k in kernels() if k._cache._cache_file._load_index()}
control, arm = load_control_config(), SimulatedArm()
theta = load_control_config().manual.array()
pidff_tick(theta, 0.01, np.zeros(1, LOOP)[0], *np.zeros((3, 4)))  # tests/test_compiled_loop.py
reference = control.hitting.reference(arm.dt)
rollout(arm, PIDFF(np.ascontiguousarray(theta), arm.dt), reference, monitor=control.safety.monitor(), seed=0)
force(np.ones(2), np.zeros(2), r0=0.01, alpha0_deg=27.5, k=1.4, p_threshold_bar=0.0, k_elastic=0.0)
config = load_table_tennis_config()
p = ball.physics_params(config)
s = np.array([0.8, 2.0, 0.3, 0.0, -5.0, 0.0, 0.0, 0.0, 0.0])
ball.first_contact(s, p, 0.001, 1.0)  # tests/test_ball.py
ball.restitution_at(p, 1.0)
filt = BallFilter(p, config.filter, np.zeros(3), np.eye(3))  # tests/test_ball_filter.py
for t in (0.0, 0.01, 0.02):
    filt.update(t, s[:3] + t * s[3:6])
filt.state_at(0.05)
compiled = {name: [str(sig) for sig in k.stats.cache_misses] for name, k in kernels() if k.stats.cache_misses}
print(json.dumps({"current": sorted(current), "compiled": compiled}))
"""


def test_a_fresh_process_loads_the_suites_specializations_from_the_cache() -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", SCRIPT], env=env, cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout.splitlines()[-1])
    if not report["current"]:
        pytest.skip("numba's cache is empty: run python -m pamarm.precompile (make test does)")
    missed = {name: sigs for name, sigs in report["compiled"].items() if name in report["current"]}
    assert not missed, (
        f"compiled although their cache is current (add them to pamarm/precompile.py): {missed}"
    )
