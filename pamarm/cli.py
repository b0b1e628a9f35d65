"""The ``pamarm`` command line: one subcommand per experiment of the paper.

Each experiment module provides ``add_arguments(parser)`` and ``run(args) -> dict``; the
dict is the experiment's result. With ``--json`` it is printed as one JSON object on
stdout; otherwise a short summary is printed. Progress and logs go to stderr, figures to
``--out``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np

COMMANDS: dict[str, tuple[str, str]] = {
    "step-response": ("pamarm.experiments.step_response", "pressure step of one muscle (paper fig:step)"),
    "ballistic": (
        "pamarm.experiments.ballistic",
        "min/max pressure switching of DoF2, DoF3 (fig:highvelacc)",
    ),
    "static": ("pamarm.experiments.static", "static angle vs pressure difference and hysteresis"),
    "track": ("pamarm.experiments.slow_tracking", "slow tracking with the manual PID (fig:tracking)"),
    "sweep-p0": ("pamarm.experiments.sweep_p0", "hitting-motion RMSE vs co-contraction p0"),
    "tune": ("pamarm.experiments.tuning", "Bayesian-optimization tuning, Algorithm 1 (alg:bo)"),
    "reweight": ("pamarm.experiments.reweight", "recompute a run's best parameters under new loss weights"),
    "reproduce": ("pamarm.report", "every experiment of the paper into one report directory"),
    "serve": ("pamarm.experiments.serve", "serve the arm to other processes: lockstep or realtime"),
    "log": ("pamarm.experiments.log", "summarise one episode log of pamarm serve"),
}


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported to add its own options."""
    parser = argparse.ArgumentParser(prog="pamarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--json", action="store_true", help="print the result as one JSON object on stdout")
        p.add_argument("-v", "--verbose", action="store_true", help="log debug messages to stderr")
        p.set_defaults(module=module)
        if name == command:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(argv[0] if argv else None).parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        result = importlib.import_module(args.module).run(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"pamarm {args.command}: error: {err}", file=sys.stderr)
        return 2
    result = _jsonable(result)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
