"""Reinforcement learning on the arm: environment speed, and a short PPO run on the residual env.

Speed (same process, after a warm-up episode each): the plain rollout loop
(``rollout()`` of ``θ_man`` on one arm), one ``pamarm/HitTrackingResidual-v0`` made with
``gymnasium.make`` stepped with zero actions (the same controller work plus the environment's),
and an ``AsyncVectorEnv`` of ``--workers`` of them (default: every core). Figures are control
ticks (environment steps) per second of the fastest of ``--episodes`` episodes, rollout and env
episodes interleaved; the target is one env >= 0.7x the rollout loop.

Learning: Stable-Baselines3's PPO (``docs/envs.md`` says why PPO) on the residual env for a fixed
budget of ``--steps`` environment steps (``--envs`` environments in one process, observations
and rewards normalized by ``VecNormalize``), the policy's mean starting near the zero
correction, i.e. near ``θ_man``. Every ``--eval-every`` steps the deterministic policy runs one
episode on the evaluation noise seed; its RMSE per DoF is the learning curve (figure
``rl_curve.png``). The RMSEs reached are compared with ``θ_man`` and a BO-tuned ``θ_opt`` rolled
out on the same seed: ``θ_opt`` comes from ``--run RUN_DIR`` (a ``pamarm tune`` run's
``result.json``; its arm and control configuration are then used throughout) or, without it,
from a short tune run here (``--tune-iterations`` per DoF; the output says so).

    python benchmarks/rl.py [--run RUN_DIR] [--steps 100000] [--json] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import pamarm.envs
from pamarm.config import from_dict
from pamarm.control.controller import PIDFF
from pamarm.control.params import ControlConfig
from pamarm.control.rollout import rollout
from pamarm.learning.losses import rmse_deg
from pamarm.learning.store import RESULT_NAME
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.arm_config import ArmConfig
from pamarm.robot.interface import N_DOF, N_MUSCLES
from pamarm.robot.sim import SimulatedArm

RESIDUAL = pamarm.envs.ENV_IDS[1]
TARGET_RATIO = 0.7
"""One environment should step at >= 0.7x the rollout loop's ticks per second."""


def _best_rates(runs: dict[str, Any], episodes: int) -> dict[str, float]:
    """Ticks/s of the fastest of ``episodes`` calls of each ``run() -> ticks``, the runs interleaved
    (so that load from other processes hits them alike), after one warm-up call each."""
    best = dict.fromkeys(runs, 0.0)
    for _ in range(episodes + 1):
        for name, run in runs.items():
            start = time.perf_counter()
            ticks = run()
            best[name] = max(best[name], ticks / (time.perf_counter() - start))
    return best


def tick_rates(arm: ArmConfig, control: ControlConfig, episodes: int, workers: int) -> dict[str, float]:
    """Ticks per second (fastest episode) of ``rollout()``, one env and a vector env of ``workers`` envs."""
    robot = SimulatedArm(arm)
    reference = control.hitting.reference(robot.dt)
    controller = PIDFF(control.manual.array(), robot.dt)
    monitor = control.safety.monitor()
    env = gym.make(RESIDUAL, arm_config=arm, control_config=control)
    zero = np.zeros(N_MUSCLES, dtype=np.float32)

    def episode() -> int:
        env.reset(seed=0)
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, _ = env.step(zero)
            steps, done = steps + 1, terminated or truncated
        return steps

    rates = _best_rates(
        {
            "rollout": lambda: rollout(robot, controller, reference, monitor=monitor, seed=0).t.size,
            "env": episode,
        },
        episodes,
    )
    env.close()

    vector = gym.vector.AsyncVectorEnv(
        [lambda: gym.make(RESIDUAL, arm_config=arm, control_config=control)] * workers
    )
    n = reference.t.size - 1
    actions = np.zeros((workers, N_MUSCLES), dtype=np.float32)

    def vector_episode() -> int:
        vector.reset(seed=list(range(workers)))
        for _ in range(n):
            vector.step(actions)
        return workers * n

    try:
        vector_rate = _best_rates({"vector": vector_episode}, episodes)["vector"]
    finally:
        vector.close()
    return {
        "rollout_steps_per_s": rates["rollout"],
        "env_steps_per_s": rates["env"],
        "vector_env_steps_per_s": vector_rate,
        "env_over_rollout": rates["env"] / rates["rollout"],
    }


def theta_opt(
    run: Path | None, iterations: int, out: Path
) -> tuple[np.ndarray, ArmConfig, ControlConfig, int, str]:
    """``θ_opt``, the arm and control configuration it was tuned on, the run's evaluation seed, its source."""
    from pamarm.experiments.tuning import run_tuning, stored_control
    from pamarm.learning.store import TrialStore
    from pamarm.learning.tuning import EVALUATION_STREAM, derived_seed

    if run is None:
        run = Path(tempfile.mkdtemp(dir=out, prefix="rl_tune_")) / "run"
        run_tuning(out_dir=run, iterations=iterations, progress=False)
        source = f"a short tune run here ({iterations} iterations per DoF, {run})"
    else:
        source = f"--run {run}"
    with TrialStore.open(run, read_only=True) as store:
        config = store.config
    theta = np.array(json.loads((run / RESULT_NAME).read_text())["theta_opt"], dtype=float)
    seed = derived_seed(int(config["seed"]), EVALUATION_STREAM)
    return theta, from_dict(ArmConfig, config["arm"]), stored_control(config), seed, source


def policy_rmse(env: gym.Env, act: Any, seed: int) -> tuple[np.ndarray, float]:
    """RMSE per DoF (deg) and return of one episode of ``act(obs) -> action`` on ``env``."""
    obs, _ = env.reset(seed=seed)
    q, q_des, total, done = [obs[:N_DOF]], [obs[4 * N_DOF : 5 * N_DOF]], 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(act(obs))
        q.append(obs[:N_DOF])
        q_des.append(obs[4 * N_DOF : 5 * N_DOF])
        total += reward
        done = terminated or truncated
    return np.rad2deg(np.sqrt(np.mean((np.array(q) - np.array(q_des)) ** 2, axis=0))), total


def train(
    arm: ArmConfig,
    control: ControlConfig,
    steps: int,
    n_envs: int,
    eval_every: int,
    seed: int,
    eval_seed: int,
) -> tuple[list[int], list[np.ndarray], np.ndarray]:
    """PPO (seed ``seed``) on the residual env; steps and RMSE per DoF (deg) at each evaluation on
    noise seed ``eval_seed``, and the final RMSE."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    kwargs = {"arm_config": arm, "control_config": control}
    venv = VecNormalize(make_vec_env(RESIDUAL, n_envs=n_envs, seed=seed, env_kwargs=kwargs), gamma=0.99)
    eval_env = gym.make(RESIDUAL, **kwargs)
    n_steps = eval_env.unwrapped.reference.t.size - 1
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=min(n_steps, max(16, steps // n_envs)),
        batch_size=250,
        n_epochs=5,
        learning_rate=3e-4,
        gamma=0.99,
        policy_kwargs={"log_std_init": -1.0, "net_arch": [64, 64]},
        seed=seed,
        device="cpu",
        verbose=0,
    )

    def act(obs: np.ndarray) -> np.ndarray:
        return model.predict(venv.normalize_obs(obs), deterministic=True)[0]

    curve_steps: list[int] = []
    curve: list[np.ndarray] = []

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps // eval_every > (self.num_timesteps - n_envs) // eval_every:
                curve_steps.append(self.num_timesteps)
                curve.append(policy_rmse(eval_env, act, eval_seed)[0])
            return True

    curve_steps.append(0)
    curve.append(policy_rmse(eval_env, act, eval_seed)[0])
    model.learn(total_timesteps=steps, callback=Evaluate())
    final = policy_rmse(eval_env, act, eval_seed)[0]
    curve_steps.append(model.num_timesteps)
    curve.append(final)
    return curve_steps, curve, final


def plot(steps: list[int], curve: list[np.ndarray], manual: np.ndarray, bo: np.ndarray, out: Path) -> Path:
    fig, axes = new_figure(1, N_DOF, width=16.0, height=3.6)
    rmse = np.array(curve)
    for dof, ax in enumerate(axes):
        ax.plot(steps, rmse[:, dof], "o-", ms=3, label="PPO residual on θ_man")
        ax.axhline(manual[dof], color="k", ls="--", label="θ_man")
        ax.axhline(bo[dof], color="C1", ls="-.", label="BO θ_opt")
        ax.set(xlabel="environment steps", ylabel="RMSE [deg]", title=DOF_LABELS[dof])
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    return save(fig, out, "rl_curve")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, default=None, help="a pamarm tune run: θ_opt and its configuration")
    p.add_argument("--steps", type=int, default=100_000, help="PPO budget, environment steps")
    p.add_argument("--envs", type=int, default=4, help="environments PPO collects from")
    p.add_argument("--eval-every", type=int, default=10_000, help="steps between learning-curve points")
    p.add_argument("--episodes", type=int, default=4, help="episodes per speed measurement")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="envs of the vector env")
    p.add_argument(
        "--tune-iterations", type=int, default=30, help="iterations per DoF of the tune run without --run"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of PPO and its environments")
    p.add_argument("--out", type=Path, default=Path("results/benchmarks"), help="figure folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="2 speed episodes, 2000 PPO steps, 2 tune iterations")
    a = p.parse_args(argv)
    if a.quick:
        a.episodes, a.steps, a.eval_every, a.tune_iterations, a.envs = 2, 2000, 1000, 2, 2
    if min(a.steps, a.envs, a.eval_every, a.episodes, a.workers, a.tune_iterations) < 1:
        p.error("--steps, --envs, --eval-every, --episodes, --workers and --tune-iterations must be >= 1")
    a.out.mkdir(parents=True, exist_ok=True)
    theta, arm, control, seed, source = theta_opt(a.run, a.tune_iterations, a.out)
    if a.run is None:
        print(f"θ_opt from {source}", file=sys.stderr)
    rates = tick_rates(arm, control, a.episodes, a.workers)
    robot = SimulatedArm(arm)
    reference = control.hitting.reference(robot.dt)
    rmse = {
        name: rmse_deg(
            rollout(robot, PIDFF(th, robot.dt), reference, monitor=control.safety.monitor(), seed=seed)
        )
        for name, th in (("manual", control.manual.array()), ("bo", theta))
    }
    start = time.perf_counter()
    steps, curve, final = train(arm, control, a.steps, a.envs, a.eval_every, a.seed, seed)
    train_s = time.perf_counter() - start
    summary = {
        **rates,
        "rmse_rl_deg": final.tolist(),
        "rmse_manual_deg": rmse["manual"].tolist(),
        "rmse_bo_deg": rmse["bo"].tolist(),
        "theta_opt_from": source,
        "algorithm": "PPO",
        "train_steps": steps[-1],
        "train_s": train_s,
        "workers": a.workers,
        "figure": str(plot(steps, curve, rmse["manual"], rmse["bo"], a.out)),
    }
    if a.json:
        print(json.dumps(summary))
        return summary
    print(
        f"ticks/s: rollout {rates['rollout_steps_per_s']:.0f}, one env {rates['env_steps_per_s']:.0f} "
        f"({rates['env_over_rollout']:.2f}x, target >= {TARGET_RATIO}x), vector env of {a.workers} "
        f"{rates['vector_env_steps_per_s']:.0f}"
    )
    print(f"θ_opt from {source}; PPO {steps[-1]} steps in {train_s:.0f} s")
    print(f"{'RMSE [deg]':<12}" + "".join(f"{d:>8}" for d in DOF_LABELS))
    for name, values in (("θ_man", rmse["manual"]), ("BO θ_opt", rmse["bo"]), ("PPO + θ_man", final)):
        print(f"{name:<12}" + "".join(f"{v:>8.2f}" for v in values))
    print(f"figure: {summary['figure']}")
    return summary


if __name__ == "__main__":
    main()
