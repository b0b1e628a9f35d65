"""The shield + aim runs past 10 000 balls side by side (``long_runs.json``): seed 0 to 20 000
(``long/``) and on to 40 000 (``long_seed0/``, resumed from ``long/``'s end), seeds 1 and 2 to 20 000
(``long_seed1/``, ``long_seed2/``).

Per run: hit and return rate and the returned balls' landing error (median) per 1 000 and per 5 000
balls (``start_posture/long/blocks.py``'s blocks), the best 500-ball window, the last 500, balls to
80/90/95 % (500-ball windows), the pace of the return rate over the last 10 000 balls (least-squares
slope of the per-1 000 rates, per 1 000 balls), aborts with their kind, the balls the limit shield
braked in and its ticks, CPU seconds, the resumes; its final policy played deterministically on HELD
(``compare.py``'s ``held``); and whether its first balls are, ball for ball, those of the shorter run
of the same seed and settings (``PREFIX``: the flight, arm, hit, return, reward and abort of each).

    python docs/results/returns/ppo/ball_estimate/aim_reward/long_runs.py
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
RUNS = {
    "seed 0, 20 000 (long/)": HERE / "long" / "ppo_scratch.json",
    "seed 0, 40 000 (long_seed0/)": HERE / "long_seed0" / "ppo_scratch.json",
    "seed 1, 20 000 (long_seed1/)": HERE / "long_seed1" / "ppo_scratch_seed1.json",
    "seed 2, 20 000 (long_seed2/)": HERE / "long_seed2" / "ppo_scratch_seed2.json",
}
"""Label: the run's JSON (``benchmarks/returns_ppo.py``)."""
PREFIX = {
    "seed 0, 20 000 (long/)": HERE / "ppo_scratch.json",
    "seed 0, 40 000 (long_seed0/)": HERE / "long" / "ppo_scratch.json",
    "seed 1, 20 000 (long_seed1/)": HERE / "ppo_scratch_seed1.json",
    "seed 2, 20 000 (long_seed2/)": HERE / "ppo_scratch_seed2.json",
}
"""Label: the shorter run whose balls should be the run's first."""
SAME = ("arm", "hit", "returned", "reward", "aborted", "shield_ticks")


def _module(path: Path, name: str) -> Any:
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def same_prefix(run: dict[str, Any], shorter: dict[str, Any]) -> dict[str, Any]:
    """Whether ``shorter``'s balls are ``run``'s first ones (the flight by name, and :data:`SAME`);
    the first ball that differs (1-based) or None."""
    a, b = run["balls"], shorter["balls"]
    n = len(b["hit"])
    first = None
    for i in range(min(n, len(a["hit"]))):
        if a["names"][a["ball"][i]] != b["names"][b["ball"][i]] or any(a[k][i] != b[k][i] for k in SAME):
            first = i + 1
            break
    return {"balls": n, "equal": first is None and len(a["hit"]) >= n, "first_difference": first}


def main() -> None:
    compare = _module(HERE.parent / "compare.py", "compare")
    blocks = compare._blocks()
    bench = blocks.benchmark()
    out: dict[str, Any] = {}
    for label, path in RUNS.items():
        if not path.is_file():
            continue
        run = json.loads(path.read_text())
        per_1000 = blocks.blocks_of(run, 1000, bench)
        per_5000 = blocks.blocks_of(run, 5000, bench)["blocks"]
        rows = bench.rows(run["balls"])
        ticks = np.array([r.get("shield_ticks", 0) for r in rows])
        rates = np.array([x["return_rate"] for x in per_1000["blocks"]][-10:])
        suffix = path.stem.removeprefix("ppo_scratch")
        out[label] = {
            "file": str(path.relative_to(HERE.parents[5])),
            "balls": per_1000["balls"],
            "cpu_s": per_1000["cpu_s"],
            "resumed": run["resumed"],
            "hit_per_1000": [x["hit_rate"] for x in per_1000["blocks"]],
            "return_per_1000": [x["return_rate"] for x in per_1000["blocks"]],
            "landing_error_m_per_1000": [x["landing_error_m_median"] for x in per_1000["blocks"]],
            "per_5000": [
                {k: x[k] for k in ("balls", "hit_rate", "return_rate", "landing_error_m_median", "flights")}
                for x in per_5000
            ],
            "best_500": per_1000["best_500"],
            "last_500": {
                "hit": round(float(np.mean([r["hit"] for r in rows[-500:]])), 3),
                "return": round(float(np.mean([r["returned"] for r in rows[-500:]])), 3),
            },
            "balls_to": {k: per_1000["summary"][f"balls_to_{k}"] for k in (80, 90, 95)},
            "return_pace_last_10000_per_1000": round(
                float(np.polyfit(np.arange(rates.size), rates, 1)[0]), 4
            ),
            "aborts": [{k: a[k] for k in ("ball", "kind", "after_touch")} for a in per_1000["aborts"]],
            "shielded_balls": int((ticks > 0).sum()),
            "shield_ticks": int(ticks.sum()),
            "held": compare.held(path.parent / f"eval_ppo_scratch{suffix}.json"),
            "first_balls_as": {
                "run": str(PREFIX[label].relative_to(HERE.parents[5])),
                **same_prefix(run, json.loads(PREFIX[label].read_text())),
            },
        }
    (HERE / "long_runs.json").write_text(json.dumps(out, indent=1))
    for label, r in out.items():
        print(label, r["return_per_1000"], r["best_500"], r["held"], r["first_balls_as"])


if __name__ == "__main__":
    main()
