"""The Ray backend of BatchRollout: the same traces as in-process, a killed worker only retried."""

from __future__ import annotations

import functools
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from pamarm import cli
from pamarm.control.batch import BatchRollout
from pamarm.control.params import load_control_config
from pamarm.control.trajectories import sine
from pamarm.experiments.sweep_p0 import run_sweep_p0
from pamarm.robot.sim import SimulatedArm

pytestmark = pytest.mark.heavy

ray = pytest.importorskip("ray")


def _jobs(n: int) -> tuple[list[np.ndarray], list[int]]:
    theta = load_control_config().manual.array()
    gains = np.linspace(0.6, 1.5, n)
    return [theta * np.array([g, 1, 1, 1, 1, 1, 1]) for g in gains], list(range(n))


def _reference(duration: float = 0.5):  # type: ignore[no-untyped-def]
    return sine(0.5, np.radians([10.0] * 4), np.zeros(4), duration=duration, dt=SimulatedArm().dt)


def _assert_same(expected: list, got: list) -> None:  # type: ignore[type-arg]
    assert len(expected) == len(got)
    for a, b in zip(expected, got, strict=True):
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.p, b.p)
        np.testing.assert_array_equal(a.u, b.u)


def test_ray_backend_gives_the_in_process_traces(local_ray: str) -> None:
    ref = _reference()
    thetas, seeds = _jobs(5)
    factory = functools.partial(SimulatedArm, None)
    with BatchRollout(factory, ref, workers=1) as local:
        expected = local.run(thetas, seeds)
    with BatchRollout(factory, ref, workers=2, backend="ray") as batch:
        got = batch.run(thetas, seeds)
        assert batch.run([], []) == []
    _assert_same(expected, got)
    assert not np.array_equal(expected[0].q, expected[1].q)  # the jobs differ: order matters
    assert ray.is_initialized()  # a Ray this process started before is left running


def test_killed_worker_costs_only_a_retry(local_ray: str) -> None:
    ref = _reference(duration=2.0)
    thetas, seeds = _jobs(8)
    factory = functools.partial(SimulatedArm, None)
    with BatchRollout(factory, ref, workers=1) as local:
        expected = local.run(thetas, seeds)
    with BatchRollout(factory, ref, workers=2, backend="ray") as batch:
        assert batch._ray is not None
        victim = batch._ray.pids()[0]
        ray_get = batch._ray._ray.get
        killed = []

        def get_then_kill(refs, *args, **kwargs):  # type: ignore[no-untyped-def]
            if not killed:  # after the first rollout came back, while the next are running
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)
            return ray_get(refs, *args, **kwargs)

        batch._ray._ray = _Patched(batch._ray._ray, get=get_then_kill)
        got = batch.run(thetas, seeds)
        assert killed == [victim]
        assert victim not in batch._ray.pids()  # Ray restarted the actor in a new process
    _assert_same(expected, got)


class _Patched:
    """A module proxy with some attributes replaced."""

    def __init__(self, module: object, **replaced: object) -> None:
        self._module, self._replaced = module, replaced

    def __getattr__(self, name: str) -> object:
        return self._replaced.get(name, getattr(self._module, name))


@pytest.mark.usefixtures("without_ray")
def test_ray_backend_without_ray_names_the_extra() -> None:
    with pytest.raises(ImportError, match=r"pip install 'pamarm\[ray\]'"):
        BatchRollout(functools.partial(SimulatedArm, None), _reference(), workers=2, backend="ray")


def test_unknown_backend_is_refused() -> None:
    with pytest.raises(ValueError, match="backend must be one of"):
        BatchRollout(functools.partial(SimulatedArm, None), _reference(), backend="dask")


@pytest.mark.parametrize("backend", ["process", "ray"])
def test_sweep_p0_on_a_backend_equals_the_sweep_on_one_robot(
    local_ray: str, backend: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--json", "sweep-p0", "--points", "3", "--workers", "2", "--backend", backend]
    assert cli.main([*argv, "--seed", "4", "--out", str(tmp_path / backend)]) == 0
    got = json.loads(capsys.readouterr().out)
    expected = run_sweep_p0(SimulatedArm(), out_dir=tmp_path / "one", points=3, seed=4)
    np.testing.assert_array_equal(got["rmse_deg"], expected["rmse_deg"])
    assert got["status"] == ["ok"] * 3
