"""Where the muscle-space env's racket starts against where the balls pass, and what a random policy
touches there: the choice of ``[start]`` in ``pamarm/configs/return_env.toml``.

    python docs/results/returns/ppo/probes/start_posture.py --launches TRAIN --balls 1000 \
        --out docs/results/returns/ppo/probes/start_posture.json

1. Postures on a 5-degree grid of DoF1-DoF3 inside the monitor's margin (DoF4 turns the blade about
   the forearm, not its centre): the share of the flights whose true path (after the handover, down
   to 0.3 m below the table's top) passes within the blade's radius of the static blade centre, and
   the median of that closest distance; for the best, the normalized pressures holding them
   (``holding_pressures``, with the racket on the hand), largest ``|c|``; for the chosen one, the
   face normal's cosine against the balls' median velocity where they pass it, per DoF4 angle.
2. ``pamarm/TableTennisReturn-v0`` without and with ``start_posture``: touches, the closest distance
   and aborts of ``--balls`` balls under the zero action and actions drawn i.i.d. per tick from
   N(0, sigma^2), clipped to [-1, 1], as a fresh PPO policy with ``log_std_init = log(sigma)`` draws them.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import pamarm.envs  # noqa: F401  (registers the envs)
from pamarm.control.params import load_control_config
from pamarm.envs.muscle_start import MuscleStart, holding_pressures, load_return_env_config
from pamarm.envs.table_tennis import ReturnSetup
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.sim import SimulatedArm
from pamarm.world.racket import N_RACKET_PARAMS, racket_geoms, racket_params
from pamarm.world.scene import placement_rotation
from pamarm.world.world import N_WORLD_PARAMS, W_BASE, W_ROTATION, racket_face


def blade(w: np.ndarray, q_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The static blade's centre and face normal (3,) at the joint angles ``q_deg`` (4,)."""
    joints = np.zeros((4, 4))
    joints[0] = joints[2] = np.deg2rad(q_deg)
    centre, normal = np.empty(3), np.empty(3)
    racket_face(joints, 0.01, 0.0, w, centre, normal)
    return centre, normal


def scan(launches: Path) -> dict:
    """Part 1 of the module docstring."""
    setup = ReturnSetup.of(
        launches=launches, ball_model=None, return_config=None, control_config=None, target=None, smash=False
    )
    cfg = setup.model.config
    w = np.zeros(N_WORLD_PARAMS)
    w[:N_RACKET_PARAMS] = racket_params(cfg.racket)
    w[W_BASE : W_BASE + 3] = cfg.placement.base
    w[W_ROTATION:] = placement_rotation(cfg.placement).ravel()
    paths = []
    for b in setup.balls.recorded:
        s = b.states[b.handover :: 5]  # every 5 ms
        paths.append(s[s[:, 2] > cfg.table.top_z - 0.3])
    rows = max(len(p) for p in paths)
    xyz = np.full((len(paths), rows, 3), 1e3)
    for i, p in enumerate(paths):
        xyz[i, : len(p)] = p[:, :3]
    grid = np.array(
        [(a, b, c, 0.0) for a in range(30, 71, 5) for b in range(-40, 76, 5) for c in range(-40, 76, 5)]
    )
    centres = np.array([blade(w, q)[0] for q in grid])
    closest = np.concatenate(
        [
            np.linalg.norm(xyz[None] - centres[k : k + 500, None, None], axis=-1).min(-1)
            for k in range(0, len(grid), 500)
        ]
    )  # (postures, flights)
    within = (closest < cfg.racket.blade_radius).mean(1)
    median = np.median(closest, 1)
    arm = SimulatedArm(load_arm_config(), end_effector=racket_geoms(cfg.racket))
    theta = load_control_config().manual.array()
    best = []
    for k in np.argsort(-within)[:30]:
        c = holding_pressures(arm, theta, MuscleStart(posture_deg=tuple(grid[k])))
        best.append(
            {
                "posture_deg": grid[k][:3].tolist(),
                "within_blade": float(within[k]),
                "closest_median_m": float(median[k]),
                "holding_max_abs": float(np.abs(c).max()),
            }
        )
    chosen = np.array(load_return_env_config().start.posture_deg)
    centre, _ = blade(w, chosen)
    v = np.median(
        [
            b.states[b.handover + np.argmin(np.linalg.norm(p[:, :3] - centre, axis=1)) * 5, 3:6]
            for b, p in zip(setup.balls.recorded, paths, strict=True)
        ],
        axis=0,
    )
    faces = [
        {
            "dof4_deg": q4,
            "cos_normal_incoming": float(-(blade(w, [*chosen[:3], q4])[1] @ v) / np.linalg.norm(v)),
        }
        for q4 in range(-90, 91, 15)
    ]
    named = {
        "ready pose": setup.control.stroke.ready_deg,
        "mid pressures' rest": (0.0, -10.0, -10.0, 0.0),
        "chosen": tuple(chosen),
    }
    poses = {}
    for name, q in named.items():
        c0, _ = blade(w, np.array(q))
        d = np.linalg.norm(xyz - c0, axis=-1).min(-1)
        poses[name] = {
            "posture_deg": list(q),
            "within_blade": float((d < cfg.racket.blade_radius).mean()),
            "closest_median_m": float(np.median(d)),
        }
    return {"flights": len(paths), "grid_postures": len(grid), "best": best, "poses": poses, "faces": faces}


def random_policy(launches: Path, balls: int, envs: int, start: bool, sigma: float | None, seed: int) -> dict:
    """Part 2 of the module docstring, one row."""
    env = gym.make_vec(
        "pamarm/TableTennisReturn-v0",
        num_envs=envs,
        vectorization_mode="vector_entry_point",
        launches=str(launches),
        parallel=False,
        start_posture=start,
    ).unwrapped
    rng = np.random.default_rng(seed)
    env.reset(seed=1000 * (seed + 1))
    cpu = time.process_time()
    while len(env.played) < balls:
        a = np.zeros((envs, 8)) if sigma is None else np.clip(rng.normal(0.0, sigma, (envs, 8)), -1.0, 1.0)
        env.step(a.astype(np.float32))
    played = env.played[:balls]
    hit = np.array([b["hit"] for b in played])
    missed = -np.array([b["reward"] for b in played if not b["hit"] and not b["aborted"]])
    return {
        "start_posture": start,
        "sigma": sigma,
        "balls": len(played),
        "touches": int(hit.sum()),
        "returned": int(sum(b["returned"] for b in played)),
        "closest_median_m_missed": float(np.median(missed)) if missed.size else None,
        "aborts": int(sum(b["aborted"] for b in played)),
        "cpu_s": time.process_time() - cpu,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--launches", type=Path, required=True)
    p.add_argument("--balls", type=int, default=1000)
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--sigma", type=float, nargs="+", default=[float(np.exp(-1)), float(np.exp(-2))])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    result = {"command": " ".join(["python", *sys.argv]), "scan": scan(args.launches), "random": []}
    print(json.dumps(result["scan"]["poses"]), flush=True)
    for start in (False, True):
        for sigma in [None, *args.sigma]:
            result["random"].append(
                random_policy(args.launches, args.balls, args.envs, start, sigma, args.seed)
            )
            print(json.dumps(result["random"][-1]), flush=True)
    args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
