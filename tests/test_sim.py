"""The simulated arm: model loading, the robot interface, determinism, non-idealities, kinematics."""

import dataclasses

import mujoco
import numpy as np
import pytest

from pamarm.config import ConfigError, from_dict, load
from pamarm.robot.arm_config import ArmConfig, NonIdealities, load_arm_config
from pamarm.robot.interface import Observation, Robot
from pamarm.robot.kinematics import forward, tool_velocity
from pamarm.robot.model import load_model
from pamarm.robot.sim import SimulatedArm

ALL_OFF = NonIdealities(**{f.name: False for f in dataclasses.fields(NonIdealities)})


def with_nonideal(**switches: bool) -> ArmConfig:
    return dataclasses.replace(ArmConfig(), nonideal=dataclasses.replace(ALL_OFF, **switches))


def pressure_sequence(arm: SimulatedArm, n: int = 60, seed: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [arm.p_min + rng.uniform(0, 1, 8) * (arm.p_max - arm.p_min) for _ in range(n)]


def run(arm: SimulatedArm, seq: list[np.ndarray]) -> list[Observation]:
    arm.reset()
    return [arm.step(p) for p in seq]


def test_model_loads_and_steps() -> None:
    model = load_model()
    data = mujoco.MjData(model)
    for _ in range(10):
        mujoco.mj_step(model, data)
    assert model.nq == 4 and np.all(np.isfinite(data.qpos))


def test_default_arm_implements_the_robot_interface() -> None:
    arm = SimulatedArm(seed=0)
    assert isinstance(arm, Robot)
    assert arm.dt == pytest.approx(0.01)
    obs = arm.reset()
    assert obs.q.shape == (4,) and obs.dq.shape == (4,) and obs.p.shape == (8,)
    obs = arm.step(arm.p_min)
    assert obs.t == pytest.approx(0.01)
    np.testing.assert_allclose(arm.vent().p_des, arm.p_min)


def test_default_config_file_equals_the_dataclass_defaults() -> None:
    assert load_arm_config() == ArmConfig()


@pytest.mark.parametrize(
    ("p_des", "message"),
    [(np.zeros(7), "shape"), (np.array([1.0] * 7 + [np.nan]), "non-finite entries at muscles \\[7\\]")],
)
def test_bad_commands_are_refused(p_des: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SimulatedArm().step(p_des)


def test_out_of_range_pressures_are_clipped_and_reported() -> None:
    arm = SimulatedArm()
    p = arm.p_min.copy()
    p[0], p[3] = 10.0, -1.0
    obs = arm.step(p)
    assert obs.p_des[0] == arm.p_max[0] and obs.p_des[3] == arm.p_min[3]
    assert obs.clipped.tolist() == [True, False, False, True, False, False, False, False]


def test_same_seed_gives_bit_identical_observations() -> None:
    a, b = SimulatedArm(seed=7), SimulatedArm(seed=7)
    seq = pressure_sequence(a)
    for oa, ob in zip(run(a, seq), run(b, seq), strict=True):
        assert np.array_equal(oa.q, ob.q) and np.array_equal(oa.p, ob.p) and np.array_equal(oa.dq, ob.dq)
    other = run(SimulatedArm(seed=8), seq)
    assert not np.array_equal(other[-1].p, run(a, seq)[-1].p)


def test_reset_with_seed_restarts_the_noise_stream() -> None:
    arm = SimulatedArm(seed=1)
    seq = pressure_sequence(arm, n=10)
    first = run(arm, seq)
    arm.reset(seed=1)
    again = [arm.step(p) for p in seq]
    assert all(np.array_equal(x.p, y.p) for x, y in zip(first, again, strict=True))


def test_ideal_sensors_report_the_true_state() -> None:
    arm = SimulatedArm(with_nonideal())
    for p in pressure_sequence(arm, n=20):
        obs = arm.step(p)
    np.testing.assert_array_equal(obs.q, arm.q_true)
    np.testing.assert_allclose(obs.p, arm.pressures)


def test_position_feedback_is_delayed_one_cycle_and_quantised() -> None:
    arm = SimulatedArm(with_nonideal(feedback_delay=True, encoder_quantisation=True))
    res = np.radians(arm.config.sensors.encoder_resolution_deg)
    previous = arm.q_true
    p = arm.p_min.copy()
    p[4] = 3.0
    for _ in range(15):
        obs = arm.step(p)
        np.testing.assert_allclose(obs.q, np.round(previous / res) * res, atol=1e-12)
        previous = arm.q_true
    assert np.abs(obs.dq[2]) > 0.1  # velocity estimated from the encoder samples


@pytest.mark.parametrize("switch", [f.name for f in dataclasses.fields(NonIdealities)])
def test_every_nonideality_changes_the_behaviour(switch: str) -> None:
    seq = pressure_sequence(SimulatedArm(), n=40)
    ideal = run(SimulatedArm(with_nonideal()), seq)
    one = run(SimulatedArm(with_nonideal(**{switch: True})), seq)
    assert not all(
        np.array_equal(x.q, y.q) and np.array_equal(x.p, y.p) for x, y in zip(ideal, one, strict=True)
    )


def test_shared_supply_sags_when_muscles_fill() -> None:
    arm = SimulatedArm()
    full = arm.supply_pressure
    arm.step(arm.p_max)
    assert arm.supply_pressure < full - 0.05


def test_forward_kinematics_matches_mujoco_site() -> None:
    arm = SimulatedArm()
    rng = np.random.default_rng(0)
    site = arm.model.site("tool").id
    for q in rng.uniform(-1.4, 1.4, (20, 4)):
        arm.data.qpos[:] = q
        mujoco.mj_kinematics(arm.model, arm.data)
        np.testing.assert_allclose(forward(q), arm.data.site_xpos[site], atol=1e-6)


def test_tool_velocity_matches_mujoco_jacobian() -> None:
    arm = SimulatedArm()
    q, dq = np.array([0.3, -0.4, 0.8, 0.2]), np.array([1.0, -2.0, 3.0, 4.0])
    arm.data.qpos[:] = q
    mujoco.mj_forward(arm.model, arm.data)
    jac = np.zeros((3, 4))
    mujoco.mj_jacSite(arm.model, arm.data, jac, None, arm.model.site("tool").id)
    np.testing.assert_allclose(tool_velocity(q, dq), jac @ dq, atol=1e-6)


def test_config_refuses_unknown_keys_wrong_types_and_ranges(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError, match=r"muscle: unknown key\(s\) \['radius'\]"):
        from_dict(ArmConfig, {"muscle": {"radius": 1.0}})
    with pytest.raises(ConfigError, match=r"pneumatics\.loop_kp: expected a number"):
        from_dict(ArmConfig, {"pneumatics": {"loop_kp": "fast"}})
    with pytest.raises(ConfigError, match=r"physics.timestep: allowed range \[1e-05, 0.002\] s, got 0.01"):
        from_dict(ArmConfig, {"physics": {"timestep": 0.01}})
    with pytest.raises(ConfigError, match=r"pneumatics\.p_min: expected a list of 8 values"):
        from_dict(ArmConfig, {"pneumatics": {"p_min": [1.0, 2.0]}})
    bad = tmp_path / "arm.toml"
    bad.write_text("[sensors]\npressure_noise_std = -1.0\n")
    with pytest.raises(
        ConfigError, match=r"arm.toml: sensors.pressure_noise_std: allowed range \[0.0, 1.0\]"
    ):
        load(ArmConfig, bad, "arm.toml")


def test_arm_refuses_inconsistent_pressure_limits() -> None:
    cfg = from_dict(ArmConfig, {"pneumatics": {"p_min": [3.0] + [0.7] * 7}})
    with pytest.raises(ConfigError, match=r"muscles \[0\]"):
        SimulatedArm(cfg)
