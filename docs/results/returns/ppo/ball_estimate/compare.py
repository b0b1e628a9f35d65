"""This round's runs side by side, per 1 000 balls (``compare.json``): the kept setting of
``start_posture/`` (same seeds, same TRAIN flights) and each run here, with its final policy on HELD.

Per run: the hit and return rates, the returned balls' landing error (median) per 1 000 balls
(``start_posture/long/blocks.py``'s blocks), the best 500-ball window, the last 500, balls to
80/90/95 %, aborts (rule and DoF), the balls the limit shield braked in, CPU seconds; and its final
policy played deterministically on HELD (``eval_ppo_scratch*.json``): return and hit rate, landing
error of the returned, flights returned of 50.

    python docs/results/returns/ppo/ball_estimate/compare.py
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
PPO = HERE.parent
RUNS = {
    "kept (start_posture/)": PPO / "start_posture",
    "kept (kept_seed2/)": HERE / "kept_seed2",
    "ball_estimate": HERE,
    "limit_shield 0.05 s / 10 deg": HERE / "shield_50ms_10deg",
    "limit_shield": HERE / "limit_shield",
    "limit_shield + aim_reward": HERE / "aim_reward",
}
"""Label: folder (each with ``ppo_scratch.json`` and seeds ``ppo_scratch_seed<s>.json``)."""


def _blocks() -> Any:
    spec = importlib.util.spec_from_file_location("blocks", PPO / "start_posture" / "long" / "blocks.py")
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def held(path: Path) -> dict[str, Any] | None:
    """A final policy on HELD (``eval_ppo_scratch*.json``), or None where not played."""
    if not path.is_file():
        return None
    balls = json.loads(path.read_text())["balls"]
    returned = np.array(balls["returned"], dtype=bool)
    error = np.array([np.nan if v is None else v for v in balls["landing_error_m"]], dtype=float)
    flights = np.array(balls["ball"])
    return {
        "balls": int(returned.size),
        "return_rate": round(float(returned.mean()), 3),
        "hit_rate": round(float(np.mean(balls["hit"])), 3),
        "landing_error_m_median": round(float(np.median(error[returned])), 3) if returned.any() else None,
        "flights_returned": [len(set(flights[returned].tolist())), len(set(flights.tolist()))],
        "aborts": int(np.sum(balls["aborted"])),
    }


def main() -> None:
    blocks = _blocks()
    bench = blocks.benchmark()
    out: dict[str, Any] = {}
    for label, folder in RUNS.items():
        for path in sorted(folder.glob("ppo_scratch*.json")):
            run = json.loads(path.read_text())
            b = blocks.blocks_of(run, 1000, bench)
            rows = bench.rows(run["balls"])
            ticks = np.array([r.get("shield_ticks", 0) for r in rows])
            suffix = path.stem.removeprefix("ppo_scratch")
            out[f"{label}, seed {run['seed']}"] = {
                "file": str(path.relative_to(PPO.parents[2])),
                "balls": b["balls"],
                "cpu_s": b["cpu_s"],
                "hit_per_1000": [x["hit_rate"] for x in b["blocks"]],
                "return_per_1000": [x["return_rate"] for x in b["blocks"]],
                "landing_error_m_per_1000": [x["landing_error_m_median"] for x in b["blocks"]],
                "best_500": b["best_500"],
                "last_500": {
                    "hit": round(float(np.mean([r["hit"] for r in rows[-500:]])), 3),
                    "return": round(float(np.mean([r["returned"] for r in rows[-500:]])), 3),
                },
                "balls_to": {k: b["summary"][f"balls_to_{k}"] for k in (80, 90, 95)},
                "aborts": [{k: a[k] for k in ("ball", "kind", "after_touch")} for a in b["aborts"]],
                "shielded_balls": int((ticks > 0).sum()),
                "held": held(folder / f"eval_ppo_scratch{suffix}.json"),
            }
    (HERE / "compare.json").write_text(json.dumps(out, indent=1))
    for label, r in out.items():
        print(label, r["return_per_1000"], r["best_500"], r["last_500"], len(r["aborts"]), r["held"])


if __name__ == "__main__":
    main()
