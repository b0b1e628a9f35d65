"""Reinforcement learning on the arm: environment speed against the physics, and PPO on the residual env.

Speed (``--json``; all in one run, the same cores, fastest of ``--episodes`` interleaved
measurements after a warm-up each), in environment steps (control periods) per second:

* ``single_env_steps_per_s``: one ``gym.make("pamarm/HitTrackingResidual-v0")``, zero actions;
* ``async_vector_steps_per_s``: Gymnasium's ``AsyncVectorEnv`` of 2 of them (a process each);
* ``vector_steps_per_s``: the native vector env of ``--arms`` (64) arms
  (``gym.make_vec(..., vectorization_mode="vector_entry_point")``, compiled, every core);
* ``bare_physics_periods_per_s``: bare ``mj_step`` of the same MuJoCo model from Python on one
  core, counted in control periods (``n_substeps`` steps each; as many periods per measurement
  as the vector env steps, so that both blocks last about as long under load);
* ``vector_vs_single`` (target >= 2.5) and ``vector_vs_bare`` (target >= 0.5), their quotients.

Training (``--train``): Stable-Baselines3 PPO on the residual env through the native vector env
(:class:`pamarm.envs.sb3.SB3VecEnv`, ``--envs`` arms), observations and rewards normalized by
``VecNormalize`` (running mean/std, clip 10, reward scaled by the discounted return's std), for
``--steps`` environment steps per run; runs for each of ``--seeds`` without and with
``arm_randomization`` (the boxes of ``identification.toml``), one process per run. Every
``--eval-every`` steps the deterministic policy runs one episode on each of 5 noise seeds never
used in training; the learning curves (return and RMSE per DoF against steps, median and min-max
band over seeds) go to ``rl_curves.png``, the policies to ``policies/<name>/``. The table
(``rl_table.md``, ``rl_train.json``) compares the final policies, median over seeds, with ``θ_man``
(RMSE ratio per DoF, target < 1 on every DoF), with ``θ_opt`` of a ``pamarm tune`` run
(``--run``, e.g. 200 iterations: sum over DoFs), and on the perturbed twin of
``benchmarks/identify.py`` (all declared parameters, seed 11). ``--report`` rebuilds the table
and figure from a finished ``--out`` folder.

    python benchmarks/rl.py [--json] [--quick]
    python benchmarks/rl.py --train --run RUN_DIR [--steps 300000] [--seeds 0 1 2] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

import pamarm.envs
from pamarm.config import to_dict
from pamarm.control.params import load_control_config
from pamarm.envs.policy import evaluate, load_policy, save_policy
from pamarm.learning.identification import perturbed
from pamarm.learning.identification_config import load_identification_config
from pamarm.learning.store import RESULT_NAME
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.interface import N_DOF, N_MUSCLES
from pamarm.robot.sim import SimulatedArm

RESIDUAL = pamarm.envs.ENV_IDS[1]
TARGETS = {"vector_vs_single": 2.5, "vector_vs_bare": 0.5}
EVAL_SEEDS = tuple(range(1_000_000, 1_000_005))
"""Noise seeds of the evaluations (training arms are seeded from ``1000 (seed + 1)``: never these)."""
TWIN_SEED = 11
"""The perturbed twin of ``benchmarks/identify.py``."""
CONFIGS = {"plain": False, "randomized": True}
"""Training runs per seed: without and with ``arm_randomization``."""


# ---------------------------------------------------------------------------- speed


def _best_rates(runs: dict[str, Any], episodes: int) -> dict[str, float]:
    """Steps/s of the fastest of ``episodes`` calls of each ``run() -> steps``, the runs interleaved
    (so that load from other processes hits them alike), after one warm-up call each."""
    best = dict.fromkeys(runs, 0.0)
    for _ in range(episodes + 1):
        for name, run in runs.items():
            start = time.perf_counter()
            steps = run()
            best[name] = max(best[name], steps / (time.perf_counter() - start))
    return best


def speeds(episodes: int, arms: int, ticks: int) -> dict[str, float]:
    """The speed figures of the module docstring; vector figures over ``ticks`` steps per measurement."""
    single = gym.make(RESIDUAL)
    n = single.unwrapped.reference.t.size - 1
    zero = np.zeros(N_MUSCLES, dtype=np.float32)

    def single_episode() -> int:
        single.reset(seed=0)
        for _ in range(n):
            single.step(zero)
        return n

    native = gym.make_vec(RESIDUAL, num_envs=arms, vectorization_mode="vector_entry_point")
    native.reset(seed=0)
    zeros = np.zeros((arms, N_MUSCLES), dtype=np.float32)

    def native_block() -> int:
        for _ in range(ticks):
            native.step(zeros)
        return arms * ticks

    asynchronous = gym.vector.AsyncVectorEnv([lambda: gym.make(RESIDUAL)] * 2)
    asynchronous.reset(seed=[0, 1])
    pair = np.zeros((2, N_MUSCLES), dtype=np.float32)

    def async_block() -> int:
        for _ in range(ticks):
            asynchronous.step(pair)
        return 2 * ticks

    arm = SimulatedArm()
    model, data = arm.model, mujoco.MjData(arm.model)
    periods = ticks * arms  # as many control periods as the vector block steps: blocks of like length

    def bare_block() -> int:
        mujoco.mj_resetData(model, data)
        for _ in range(periods * arm.n_substeps):
            mujoco.mj_step(model, data)
        return periods

    try:
        rates = _best_rates(
            {"single": single_episode, "async": async_block, "vector": native_block, "bare": bare_block},
            episodes,
        )
    finally:
        asynchronous.close()
        native.close()
        single.close()
    return {
        "single_env_steps_per_s": rates["single"],
        "async_vector_steps_per_s": rates["async"],
        "vector_steps_per_s": rates["vector"],
        "bare_physics_periods_per_s": rates["bare"],
        "vector_vs_single": rates["vector"] / rates["single"],
        "vector_vs_bare": rates["vector"] / rates["bare"],
        "arms": arms,
    }


# ---------------------------------------------------------------------------- training


def _ppo_settings(quick: bool) -> dict[str, Any]:
    """PPO's settings: 16 arms x 256 steps per update, 10 epochs of minibatches of 512."""
    return {
        "n_steps": 64 if quick else 256,
        "batch_size": 256 if quick else 512,
        "n_epochs": 4 if quick else 10,
        "learning_rate": 3e-4,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "policy_kwargs": {"log_std_init": -1.0, "net_arch": [64, 64]},
    }


def train_run(job: dict[str, Any]) -> dict[str, Any]:
    """One PPO run (``job``: name, seed, randomized, steps, envs, eval_every, quick, out); saves the
    policy and returns its learning curve."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from pamarm.envs.sb3 import SB3VecEnv

    torch.set_num_threads(1)
    options: dict[str, Any] = {"arm_randomization": True} if job["randomized"] else {}
    venv = VecNormalize(
        SB3VecEnv.make(RESIDUAL, n_envs=job["envs"], parallel=False, **options), gamma=0.99, clip_obs=10.0
    )
    venv.seed(1000 * (job["seed"] + 1))
    model = PPO("MlpPolicy", venv, seed=job["seed"], device="cpu", verbose=0, **_ppo_settings(job["quick"]))
    folder = Path(job["out"]) / "policies" / job["name"]
    curve: dict[str, list[Any]] = {"steps": [], "return": [], "rmse_deg": [], "wall_s": []}
    start = time.perf_counter()

    def act(obs: np.ndarray) -> np.ndarray:
        return model.predict(venv.normalize_obs(obs).astype(np.float32), deterministic=True)[0]

    def point() -> None:
        result = evaluate(act, RESIDUAL, EVAL_SEEDS)
        curve["steps"].append(int(model.num_timesteps))
        curve["return"].append(float(np.mean(result.returns)))
        curve["rmse_deg"].append(np.median(result.rmse_deg, axis=0).tolist())
        curve["wall_s"].append(time.perf_counter() - start)
        (folder.parent / f"{job['name']}_curve.json").write_text(json.dumps(curve))
        save_policy(folder, model, venv, RESIDUAL, options)

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if (
                self.num_timesteps // job["eval_every"]
                > (self.num_timesteps - job["envs"]) // job["eval_every"]
            ):
                point()
            return True

    folder.mkdir(parents=True, exist_ok=True)
    point()
    model.learn(total_timesteps=job["steps"], callback=Evaluate())
    point()
    return {"name": job["name"], **curve}


def twin_config() -> ArmConfig:
    """The perturbed twin of ``benchmarks/identify.py`` (every declared parameter, seed 11)."""
    return perturbed(load_arm_config(), load_identification_config().parameters, TWIN_SEED)


def report(out: Path, run: Path | None, seeds: list[int]) -> dict[str, Any]:
    """Evaluate the saved policies of ``out`` and ``θ_man`` / ``θ_opt`` on the evaluation seeds, on the
    default arm and the twin; write ``rl_table.md``, ``rl_train.json`` and ``rl_curves.png``."""
    control = load_control_config()
    twin = twin_config()
    zero = lambda obs: np.zeros((obs.shape[0], N_MUSCLES), dtype=np.float32)  # noqa: E731
    baselines = {"θ_man": control.manual.array()}
    if run is not None:
        baselines["θ_opt"] = np.array(json.loads((run / RESULT_NAME).read_text())["theta_opt"], dtype=float)
    arms = {"default arm": {}, "perturbed twin": {"arm_config": twin}}
    rows: dict[str, dict[str, Any]] = {}
    for name, theta in baselines.items():
        rows[name] = {
            where: evaluate(zero, RESIDUAL, EVAL_SEEDS, theta=theta, **opts).rmse_deg.mean(axis=0).tolist()
            for where, opts in arms.items()
        }
    curves: dict[str, list[dict[str, Any]]] = {}
    for config in CONFIGS:
        per_seed = {where: [] for where in arms}
        for seed in seeds:
            name = f"{config}_seed{seed}"
            policy = load_policy(out / "policies" / name)
            for where, opts in arms.items():
                per_seed[where].append(
                    evaluate(policy.act, RESIDUAL, EVAL_SEEDS, **opts).rmse_deg.mean(axis=0)
                )
            curves.setdefault(config, []).append(
                json.loads((out / "policies" / f"{name}_curve.json").read_text())
            )
        rows[f"PPO {config}"] = {where: np.median(v, axis=0).tolist() for where, v in per_seed.items()}
        rows[f"PPO {config}"]["per_seed"] = {w: np.array(v).tolist() for w, v in per_seed.items()}
    summary = {"rmse_deg": rows, "eval_seeds": list(EVAL_SEEDS), "seeds": seeds, "twin": to_dict(twin)}
    man = np.array(rows["θ_man"]["default arm"])
    for config in CONFIGS:
        ppo = np.array(rows[f"PPO {config}"]["default arm"])
        summary[f"ratio_to_manual_{config}"] = (ppo / man).tolist()
        if "θ_opt" in rows:
            summary[f"sum_vs_opt_{config}"] = [float(ppo.sum()), float(np.sum(rows["θ_opt"]["default arm"]))]
    summary["figure"] = str(plot_curves(curves, rows, out))
    summary["train"] = {
        c: [{"steps": cv["steps"][-1], "wall_s": cv["wall_s"][-1]} for cv in curves[c]] for c in curves
    }
    (out / "rl_train.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False))
    (out / "rl_table.md").write_text(table(rows, summary))
    return summary


def table(rows: dict[str, dict[str, Any]], summary: dict[str, Any]) -> str:
    lines = [
        f"RMSE per DoF [deg], mean over the {len(EVAL_SEEDS)} evaluation noise seeds (PPO: median over "
        f"training seeds {summary['seeds']})",
        "",
        "| controller | arm | " + " | ".join(DOF_LABELS) + " | sum |",
        "|---|---|" + "---|" * (N_DOF + 1),
    ]
    for name, row in rows.items():
        for where in ("default arm", "perturbed twin"):
            values = row[where]
            lines.append(
                f"| {name} | {where} | " + " | ".join(f"{v:.2f}" for v in values) + f" | {sum(values):.2f} |"
            )
    return "\n".join(lines) + "\n"


def plot_curves(curves: dict[str, list[dict[str, Any]]], rows: dict[str, dict[str, Any]], out: Path) -> Path:
    """Return and RMSE per DoF against environment steps: median and min-max band over seeds."""
    fig, axes = new_figure(1, N_DOF + 1, width=20.0, height=3.6)
    for c, (config, runs) in enumerate(curves.items()):
        length = min(len(r["steps"]) for r in runs)
        steps = np.array(runs[0]["steps"][:length])
        returns = np.array([r["return"][:length] for r in runs])
        rmse = np.array([r["rmse_deg"][:length] for r in runs])
        color = f"C{c}"
        axes[0].plot(steps, np.median(returns, axis=0), color=color, label=f"PPO {config}")
        axes[0].fill_between(steps, returns.min(axis=0), returns.max(axis=0), color=color, alpha=0.2)
        for dof in range(N_DOF):
            ax = axes[dof + 1]
            ax.plot(steps, np.median(rmse[:, :, dof], axis=0), color=color, label=f"PPO {config}")
            ax.fill_between(
                steps, rmse[:, :, dof].min(axis=0), rmse[:, :, dof].max(axis=0), color=color, alpha=0.2
            )
    for dof in range(N_DOF):
        ax = axes[dof + 1]
        ax.axhline(rows["θ_man"]["default arm"][dof], color="k", ls="--", label="θ_man")
        if "θ_opt" in rows:
            ax.axhline(rows["θ_opt"]["default arm"][dof], color="C3", ls="-.", label="θ_opt (BO)")
        ax.set(xlabel="environment steps", ylabel="RMSE [deg]", title=DOF_LABELS[dof])
        ax.grid(True, alpha=0.3)
    axes[0].set(xlabel="environment steps", ylabel="return (mean of 5 seeds)", title="return")
    axes[0].grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    return save(fig, out, "rl_curves")


def train(args: argparse.Namespace) -> dict[str, Any]:
    """Every run of ``--seeds`` x :data:`CONFIGS` (a process each, ``--workers`` at once), then the report."""
    jobs = [
        {
            "name": f"{config}_seed{seed}",
            "seed": seed,
            "randomized": randomized,
            "steps": args.steps,
            "envs": args.envs,
            "eval_every": args.eval_every,
            "quick": args.quick,
            "out": str(args.out),
        }
        for seed in args.seeds
        for config, randomized in CONFIGS.items()
    ]
    start = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(min(args.workers, len(jobs))) as pool:
        for result in pool.imap_unordered(train_run, jobs):
            print(
                f"{result['name']}: {result['steps'][-1]} steps in {result['wall_s'][-1]:.0f} s",
                file=sys.stderr,
            )
    summary = report(args.out, args.run, args.seeds)
    summary["train_wall_s"] = time.perf_counter() - start
    summary["budget_steps_per_run"] = args.steps
    summary["ppo"] = _ppo_settings(args.quick) | {"n_envs": args.envs}
    (args.out / "rl_train.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False))
    return summary


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="short measurements; --train: 2000 steps, 1 seed")
    p.add_argument("--episodes", type=int, default=3, help="measurements per speed figure (fastest kept)")
    p.add_argument("--arms", type=int, default=64, help="arms of the native vector env")
    p.add_argument("--train", action="store_true", help="train PPO (see the module docstring)")
    p.add_argument("--report", action="store_true", help="only rebuild the table and figure of --out")
    p.add_argument("--run", type=Path, default=None, help="a pamarm tune run: θ_opt to compare with")
    p.add_argument("--steps", type=int, default=300_000, help="environment steps per training run")
    p.add_argument("--envs", type=int, default=16, help="arms PPO collects from")
    p.add_argument("--eval-every", type=int, default=25_000, help="steps between learning-curve points")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    p.add_argument("--workers", type=int, default=6, help="training runs at a time")
    p.add_argument("--out", type=Path, default=Path("results/benchmarks/rl"), help="output folder")
    a = p.parse_args(argv)
    if a.quick:
        a.episodes = min(a.episodes, 1)
        if a.train:
            a.steps, a.eval_every, a.seeds, a.envs = 2000, 1000, a.seeds[:1], 4
    if min(a.steps, a.envs, a.eval_every, a.episodes, a.arms, a.workers) < 1:
        p.error("--steps, --envs, --eval-every, --episodes, --arms and --workers must be >= 1")
    a.out.mkdir(parents=True, exist_ok=True)
    if a.train or a.report:
        summary = train(a) if a.train else report(a.out, a.run, a.seeds)
        if not a.json:
            print((a.out / "rl_table.md").read_text())
    else:
        summary = speeds(a.episodes, a.arms, 100 if a.quick else 500)
        if not a.json:
            for key, value in summary.items():
                target = f" (target >= {TARGETS[key]})" if key in TARGETS else ""
                print(f"{key}: {value:.3g}{target}")
    if a.json:
        print(json.dumps(summary, ensure_ascii=False))
    return summary


if __name__ == "__main__":
    main()
