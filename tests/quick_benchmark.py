"""Run a benchmark's ``--quick --json`` mode in a fresh interpreter (shared by the benchmark tests)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def quick(script: str, *args: str, timeout: float = 600.0) -> tuple[dict[str, Any], str]:
    """The JSON object that ``benchmarks/SCRIPT --quick --json ARGS`` prints last, and its stderr."""
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), "--quick", "--json", *args],
        capture_output=True,
        text=True,
        check=True,
        timeout=timeout,
    )
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


def positive(x: float) -> bool:
    """``x`` is a finite positive number (a time or a rate: no upper bound on a loaded machine)."""
    return math.isfinite(x) and x > 0.0
