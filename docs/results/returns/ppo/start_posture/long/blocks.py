"""The long runs of PPO from scratch, block by block: per ``--block`` balls of every run in ``--out``
(``ppo_scratch*.json`` of ``benchmarks/returns_ppo.py``), the hit and return rates, the returned
balls' landing error and outgoing speed (median), the flights played, returned at least once and
returned at least half the times drawn, the aborts; per run, the best window of 500 balls,
balls to 80/90/95 % (500-ball windows, the benchmark's summary) and every abort's ball, time and rule.

    python docs/results/returns/ppo/start_posture/long/blocks.py \
        --out docs/results/returns/ppo/start_posture/long --block 5000
"""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[6]


def benchmark() -> Any:
    """``benchmarks/returns_ppo.py`` as a module (its ``rows``, ``curve_of``, ``abort_kind``, ``WINDOW``)."""
    spec = importlib.util.spec_from_file_location("returns_ppo", REPO / "benchmarks" / "returns_ppo.py")
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def _median(values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    return round(float(np.median(values)), 3) if values.size else None


def blocks_of(run: dict[str, Any], block: int, bench: Any) -> dict[str, Any]:
    """One run's blocks of ``block`` balls and its best window (module docstring)."""
    balls = run["balls"]
    hit = np.array(balls["hit"], dtype=bool)
    returned = np.array(balls["returned"], dtype=bool)
    error = np.array([np.nan if v is None else v for v in balls["landing_error_m"]], dtype=float)
    speed = np.array([np.nan if v is None else v for v in balls["ball_speed_out_mps"]], dtype=float)
    reasons = balls["reason"]
    flight = np.array(balls["ball"])
    out = []
    for start in range(0, hit.size, block):
        s = slice(start, min(start + block, hit.size))
        r = returned[s]
        played = np.unique(flight[s])
        share = np.array([r[flight[s] == f].mean() for f in played])
        out.append(
            {
                "balls": [start + 1, s.stop],
                "hit_rate": round(float(hit[s].mean()), 4),
                "return_rate": round(float(r.mean()), 4),
                "landing_error_m_median": _median(error[s][r]),
                "speed_out_mps_median": _median(speed[s][r]),
                "flights": [int(played.size), int((share > 0).sum()), int((share >= 0.5).sum())],
                "aborts": sum(1 for x in reasons[s] if x),
            }
        )
    curve = bench.curve_of(bench.rows(balls))
    rate = curve.rate(bench.WINDOW)[bench.WINDOW - 1 :]
    best = int(np.argmax(rate))
    kinds = [bench.abort_kind(row) for row in bench.rows(balls)]
    aborts = [
        {"ball": i + 1, "reason": x, "kind": kinds[i], "after_touch": bool(hit[i])}
        for i, x in enumerate(reasons)
        if x
    ]
    keys = ("balls_to_80", "balls_to_90", "balls_to_95", "return_rate_final", "hit_rate_final")
    return {
        "seed": run["seed"],
        "balls": int(hit.size),
        "cpu_s": round(run["cpu_s"], 1),
        "abort_penalty": run.get("abort_penalty"),
        "best_500": {"return_rate": round(float(rate[best]), 4), "ending_at_ball": best + bench.WINDOW},
        "summary": {k: run["summary"][k] for k in keys},
        "blocks": out,
        "aborts": aborts,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--block", type=int, default=5000, help="balls per block")
    args = p.parse_args()
    bench = benchmark()
    result = {
        path.stem: blocks_of(json.loads(path.read_text()), args.block, bench)
        for path in sorted(args.out.glob("ppo_scratch*.json"))
    }
    (args.out / "blocks.json").write_text(json.dumps({"block": args.block, "runs": result}, indent=1))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
