"""``pamarm log FILE``: summarize one episode log of the robot server (:mod:`pamarm.robot.log`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from pamarm.robot.log import summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="an episode log (.parquet) written by pamarm serve --log-dir")


def run(args: argparse.Namespace) -> dict[str, Any]:
    return summary(args.file)
