"""``pamarm ball-predict DIR... --observe-s T --plane-y Y``: recorded flights' crossing of a plane, predicted.

For every flight, the tracker's filter reads its positions of the first ``T`` seconds; the model
carries the estimate on to the plane ``y = Y`` (the recordings' frame), compared with the
crossing interpolated in the recording (``docs/ball.md``, Prediction). The default model is the
packaged fit, ``pamarm/configs/ball.toml``.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from pamarm.experiments.ball_fit import PLANE_Y, add_flights_argument, flagged_of, flights_of
from pamarm.experiments.common import add_number, bounded_float, config_file
from pamarm.world import fit as fitting
from pamarm.world.recordings import crossing


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_flights_argument(parser)
    parser.add_argument(
        "--model",
        type=config_file(fitting.load_model),
        default=None,
        metavar="BALL_TOML",
        help="the fitted ball model (the ball.toml of `pamarm ball-fit`; default: the packaged "
        "pamarm/configs/ball.toml)",
    )
    parser.add_argument(
        "--estimator",
        choices=fitting.ESTIMATORS,
        default="auto",
        help="the state from the observed window: the batch MAP fit of the window, the online "
        "unscented Kalman filter, or auto (default): the batch fit before the bounce, the filter after",
    )
    add_number(
        parser, "--observe-s", bounded_float(0.02, 5.0, "s"), 0.2, "observed window: the first T seconds"
    )
    add_number(
        parser,
        "--plane-y",
        bounded_float(-5.0, 5.0, "m"),
        PLANE_Y,
        "the plane y = Y whose crossing is predicted",
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    model = fitting.load_model(args.model)
    flights, refused = flights_of(args, model.config)
    skipped: list[str] = []
    judged: list[fitting.Prediction] = []
    for f in flights:
        if crossing(f, args.plane_y) is None:
            skipped.append(str(f.path))
            continue
        q = fitting.predict_crossing(
            f, model.config, model.prior(f.launcher), args.observe_s, args.plane_y, estimator=args.estimator
        )
        if q is None:
            refused.append(
                {"file": str(f.path), "reason": f"no prediction from the first {args.observe_s} s"}
            )
            continue
        judged.append(q)
    errors = np.array([q.error_m for q in judged])
    times = np.array([q.time_error_s for q in judged])
    by_launcher = {}
    for name in sorted({q.flight.launcher for q in judged}):
        e = np.array([q.error_m for q in judged if q.flight.launcher == name])
        by_launcher[name] = {
            "n": len(e),
            "median_error_m": float(np.median(e)),
            "p90_error_m": float(np.percentile(e, 90)),
        }
    return {
        "n": len(judged),
        "refused": refused,
        "flagged": flagged_of(flights),
        "skipped": skipped,
        "median_error_m": float(np.median(errors)) if len(errors) else None,
        "p90_error_m": float(np.percentile(errors, 90)) if len(errors) else None,
        "median_time_error_s": float(np.median(times)) if len(times) else None,
        "per_launcher": by_launcher,
        "observe_s": args.observe_s,
        "estimator": args.estimator,
        "plane_y_m": args.plane_y,
    }
