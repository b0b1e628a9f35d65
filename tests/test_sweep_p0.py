"""The co-contraction sweep (``pamarm sweep-p0``) on the default arm: RMSE per grid point, the period."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pamarm.control.params import load_control_config
from pamarm.control.trace import Status
from pamarm.experiments.sweep_p0 import grid, run_sweep_p0, sweep
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.sim import SimulatedArm

CONTROL = load_control_config()


def test_sweep_on_a_three_point_grid_returns_one_rmse_per_dof_and_point():
    p0 = grid(3)
    np.testing.assert_allclose(p0, [0.05, 0.5, 0.95])
    arm = SimulatedArm()
    hit, monitor = CONTROL.hitting.reference(arm.dt), CONTROL.safety.monitor()
    s = sweep(arm, CONTROL.manual.array(), hit, p0, monitor)
    assert s.rmse_deg.shape == (3, 4) and np.all(np.isfinite(s.rmse_deg))
    assert s.status == [Status.OK] * 3
    summary = s.summary()
    assert len(summary["argmin_p0"]) == 4 and len(summary["interior"]) == 4
    assert np.array(summary["rmse_deg"]).shape == (3, 4)
    # Both ends leave almost no authority (eq:dpcorr) and DoF2-4 slack at 0.05: the middle wins.
    assert summary["n_interior"] == 4
    with pytest.raises(ValueError, match="at least 3"):
        grid(2)


def test_sweep_takes_the_control_period_from_the_robot(tmp_path: Path) -> None:
    config = load_arm_config()
    physics = dataclasses.replace(config.physics, control_period=0.005)
    arm = SimulatedArm(dataclasses.replace(config, physics=physics))
    swept = run_sweep_p0(arm, out_dir=tmp_path, points=3, seed=0)
    assert swept["status"] == ["ok"] * 3 and np.asarray(swept["rmse_deg"]).shape == (3, 4)
    assert Path(swept["figure"]).is_file()
