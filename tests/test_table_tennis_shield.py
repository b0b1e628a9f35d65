"""``limit_shield=True`` of ``pamarm/TableTennisReturn-v0`` (issue 34): a DoF heading into the safety
monitor's margin is braked in the action map; bang-bang swings that abort without it do not with it;
the checkers and the vector env arm for arm hold; the monitor is unchanged."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from vector_replay import assert_single_envs_replay, vector_steps

import pamarm.envs
from pamarm.envs.limit_shield import LimitShield, shielded

DIRECT, RESIDUAL = pamarm.envs.RETURN_ENV_IDS
LAUNCHES = Path(__file__).parent / "data" / "ball-trajectories"


def test_the_shield_brakes_only_a_dof_heading_into_its_margin() -> None:
    shield = LimitShield(lookahead_s=0.1, guard_deg=10.0)
    lo, hi = np.deg2rad(np.full(4, -80.0)), np.deg2rad(np.full(4, 80.0))
    u = np.full((4, 8), 0.3)
    q = np.deg2rad(np.array([[65.0, 0, 0, 0], [65.0, 0, 0, 0], [-65.0, 0, 0, 0], [75.0, 0, 0, 0]]))
    dq = np.zeros((4, 4))
    dq[:, 0] = [2.0, 0.5, -2.0, -1.0]  # rad/s: 65 + 11.5 deg ahead; 65 + 2.9; -65 - 11.5; 75 heading away
    out, braked = shielded(u, q, dq, lo, hi, shield)
    assert braked[:, 0].tolist() == [True, False, True, False] and not braked[:, 1:].any()
    assert out[0, :2].tolist() == [-1.0, 1.0] and out[2, :2].tolist() == [1.0, -1.0]  # away from the margin
    np.testing.assert_array_equal(out[[1, 3]], u[[1, 3]])
    np.testing.assert_array_equal(out[:, 2:], u[:, 2:])
    np.testing.assert_array_equal(u, 0.3)  # the input is not changed


def _bang_bang(shield: bool, arms: int = 16, ticks: int = 1500, hold: int = 20) -> list[dict]:
    """The balls of ``arms`` arms from the start posture under bang-bang actions (every muscle at one
    of its bounds, drawn anew every ``hold`` ticks), with or without the shield."""
    venv = gym.make_vec(
        DIRECT,
        num_envs=arms,
        vectorization_mode="vector_entry_point",
        launches=LAUNCHES,
        start_posture=True,
        limit_shield=shield,
    )
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    for k in range(ticks):
        if k % hold == 0:
            actions = rng.choice([-1.0, 1.0], (arms, 8))
        venv.step(actions)
    played = list(venv.unwrapped.played)
    venv.close()
    return played


def test_bang_bang_swings_that_abort_without_the_shield_do_not_with_it() -> None:
    bare, shielded_ = _bang_bang(False), _bang_bang(True)
    aborts = [b for b in bare if b["aborted"]]
    assert len(aborts) >= 3 and {b["abort_rule"] for b in aborts} == {"margin"}
    assert all(b["shield_ticks"] == 0 for b in bare)
    assert not any(b["aborted"] for b in shielded_) and len(shielded_) > 150
    assert sum(b["shield_ticks"] > 0 for b in shielded_) > 30  # it braked, counted per ball


def test_the_env_with_the_shield_passes_both_checkers_and_refuses_bad_options(tmp_path: Path) -> None:
    from pamarm.config import ConfigError

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the unbounded observation box
        env = gym.make(DIRECT, launches=LAUNCHES, start_posture=True, limit_shield=True).unwrapped
        check_env(env, skip_render_check=True)
        sb3_check_env(env)
    with pytest.raises(ValueError, match="limit_shield"):
        gym.make(RESIDUAL, launches=LAUNCHES, limit_shield=True)
    with pytest.raises(ValueError, match="limit_shield"):
        gym.make(DIRECT, launches=LAUNCHES, limit_shield=3)
    bad = tmp_path / "return_env.toml"
    bad.write_text("[shield]\nguard_deg = 60.0\n")
    with pytest.raises(ConfigError, match="guard_deg"):
        gym.make(DIRECT, launches=LAUNCHES, limit_shield=bad)


def test_the_vector_env_with_the_shield_is_the_single_env_arm_for_arm() -> None:
    n, seed, ticks = 2, 3, 200
    actions = np.repeat(np.random.default_rng(2).choice([-1.0, 1.0], (ticks // 20, n, 8)), 20, axis=0)
    options = {"launches": LAUNCHES, "start_posture": True, "limit_shield": True}
    venv = gym.make_vec(DIRECT, num_envs=n, vectorization_mode="vector_entry_point", **options)
    rows, steps = vector_steps(venv, actions, seed)
    ticks_v = [b["shield_ticks"] for b in venv.unwrapped.played]
    assert_single_envs_replay(lambda: gym.make(DIRECT, **options), actions, seed, rows, steps)
    assert sum(ticks_v) + venv.unwrapped._readout.shield_ticks.sum() > 0  # it braked
    venv.close()
