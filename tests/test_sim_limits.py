"""The plant's limits: mechanical stops that hold in every accepted configuration, stability, clean faults.

The real arm has mechanical stops at +-``joint_limit_deg``; with all the passive safety of the
muscles switched off (the ``[nonideal]`` switches) a ballistic switch drives the joints into
them at up to ~70 rad/s, and the stops must still hold to a fraction of a degree.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pamarm.config import ConfigError, from_dict, to_dict
from pamarm.experiments.ballistic import ballistic
from pamarm.robot.arm_config import ArmConfig, NonIdealities
from pamarm.robot.interface import RobotFault
from pamarm.robot.sim import SimulatedArm

STOP_TOLERANCE_DEG = 0.5
ALL_OFF = NonIdealities(**{f.name: False for f in dataclasses.fields(NonIdealities)})
SWITCHES = [f.name for f in dataclasses.fields(NonIdealities)]


def with_physics(cfg: ArmConfig, **physics: object) -> ArmConfig:
    return dataclasses.replace(cfg, physics=dataclasses.replace(cfg.physics, **physics))


def past_stop_deg(arm: SimulatedArm) -> float:
    """Largest excursion past a stop over the physics log, deg (negative: never reached)."""
    return float(np.degrees(np.abs(arm.physics_log().q).max() - arm.q_max[0]))


CASES = {
    "all off": dataclasses.replace(ArmConfig(), nonideal=ALL_OFF),
    **{
        f"{s} off": dataclasses.replace(
            ArmConfig(), nonideal=dataclasses.replace(NonIdealities(), **{s: False})
        )
        for s in SWITCHES
    },
    "all off, joint limit 60 deg": with_physics(
        dataclasses.replace(ArmConfig(), nonideal=ALL_OFF), joint_limit_deg=60.0
    ),
    "all off, no armature, 0.5 ms": with_physics(
        dataclasses.replace(ArmConfig(), nonideal=ALL_OFF), armature=(0.0,) * 4, timestep=0.0005
    ),
    "all off, 2 ms, heavier armature": with_physics(
        dataclasses.replace(
            ArmConfig(),
            nonideal=ALL_OFF,
            physics=dataclasses.replace(ArmConfig().physics, armature=(4e-3,) * 4),
        ),
        timestep=0.002,
    ),
    "all off, joint limit 120 deg": with_physics(
        dataclasses.replace(ArmConfig(), nonideal=ALL_OFF), stop_lookahead=5.0
    ),
    "no volume change, 0.01 ms physics step": with_physics(
        dataclasses.replace(ArmConfig(), nonideal=dataclasses.replace(NonIdealities(), volume_change=False)),
        timestep=1e-5,
    ),
    "all off, softest stops": with_physics(
        dataclasses.replace(ArmConfig(), nonideal=ALL_OFF),
        stop_time_constant=0.004,
        stop_impedance=(0.99, 0.99),
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_ballistic_switching_never_passes_a_stop(name: str) -> None:
    arm = SimulatedArm(CASES[name], log_physics=True)
    ballistic(arm)
    assert past_stop_deg(arm) <= STOP_TOLERANCE_DEG, name


def test_every_switch_off_still_reaches_the_stops_and_holds_them() -> None:
    arm = SimulatedArm(CASES["all off"], log_physics=True)
    ballistic(arm)
    assert past_stop_deg(arm) > -0.5  # the joints really are driven into the stops ...
    assert np.abs(arm.physics_log().dq).max() > math.radians(2000.0)  # ... fast


def test_the_unstable_combination_from_the_field_is_refused_with_the_keys_to_change() -> None:
    cfg = from_dict(
        ArmConfig,
        {
            "physics": {"timestep": 0.002, "armature": [0.0] * 4},
            "transmission": {"tendon_stiffness": 1e8, "joint_damping": [0.0] * 4},
        },
    )
    with pytest.raises(ConfigError, match=r"physics.timestep \(0.002 s\) is too long.*allowed: timestep <"):
        SimulatedArm(cfg)


@pytest.mark.parametrize(
    ("table", "key", "value"),
    [("muscle", "alpha0_deg", 10.0), ("transmission", "tendon_stiffness", 1e3)],
)
def test_configurations_found_to_fling_a_joint_through_its_stop_are_refused(
    table: str, key: str, value: float
) -> None:
    # Hypothesis found both: a 10 deg braid angle (7x the muscle force) with the volume change off,
    # and a 1 kN/m tendon with the slack off, drove DoF4 past its stop by 5-9 deg.
    with pytest.raises(ConfigError, match=rf"{table}.{key}: allowed range"):
        from_dict(ArmConfig, {table: {key: value}})


def leaves(cls: type, prefix: str = "") -> list[tuple[str, dataclasses.Field]]:
    out = []
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(f.type if not isinstance(f.type, str) else None):
            continue
        out.append((f"{prefix}{f.name}", f))
    return out


def value_strategy(default: object, meta: dict) -> st.SearchStrategy:
    lo, hi = meta.get("lo"), meta.get("hi")
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        return st.integers(int(lo), int(hi))
    if isinstance(default, tuple):
        elem = value_strategy(default[0], meta)
        return st.lists(elem, min_size=len(default), max_size=len(default))
    # extremes of the range more often than a uniform draw would give them
    return st.one_of(st.sampled_from([lo, hi, default]), st.floats(lo, hi, allow_nan=False))


def config_strategy() -> st.SearchStrategy:
    """Arm configurations with every leaf inside its allowed range (some keys at a time)."""
    defaults = to_dict(ArmConfig())
    tables = {}
    for table in dataclasses.fields(ArmConfig):
        cls = table.default_factory
        tables[table.name] = {
            f.name: value_strategy(getattr(cls(), f.name), f.metadata) for f in dataclasses.fields(cls)
        }

    @st.composite
    def build(draw: st.DrawFn) -> dict:
        data = {name: dict(values) for name, values in defaults.items()}
        chosen = draw(
            st.lists(st.sampled_from([(t, k) for t in tables for k in tables[t]]), min_size=1, max_size=8)
        )
        for table, key in chosen:
            data[table][key] = draw(tables[table][key])
        return data

    return build()


@settings(
    max_examples=25,
    derandomize=True,  # the same examples on every run; raise max_examples locally to explore more
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(data=config_strategy(), seed=st.integers(0, 2**31 - 1))
def test_any_accepted_configuration_runs_cleanly_inside_its_stops(
    data: dict, seed: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # a diverging run makes MuJoCo write MUJOCO_LOG.TXT in the working directory
    try:
        arm = SimulatedArm(from_dict(ArmConfig, data), log_physics=True)
    except ConfigError:
        return  # refused with a message naming the key: a clean outcome
    rng = np.random.default_rng(seed)
    p = np.where(rng.random(8) < 0.5, arm.p_min, arm.p_max)
    try:
        arm.reset(seed=seed)
        for _ in range(round(0.6 / arm.dt)):
            flip = rng.random(8) < 0.1
            p = np.where(flip, np.where(p == arm.p_min, arm.p_max, arm.p_min), p)
            obs = arm.step(p)
            assert all(np.isfinite(getattr(obs, name)).all() for name in ("q", "dq", "p"))
    except RobotFault as fault:
        assert "diverged" in str(fault)
    assert past_stop_deg(arm) <= STOP_TOLERANCE_DEG
