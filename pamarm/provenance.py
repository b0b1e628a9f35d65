"""Where a result came from: the running code's version and configuration differences.

Used by the trial store (``pamarm.learning.store``), the robot server's episode logs and the
identification experiments, so it sits at the bottom layer beside ``config.py``.
"""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def code_version() -> dict[str, Any]:
    """``{"pamarm": version, "git_commit": sha or None, "git_dirty": bool or None}`` of the running code."""
    try:
        version = importlib.metadata.version("pamarm")
    except importlib.metadata.PackageNotFoundError:
        version = None
    root = Path(__file__).resolve().parents[1]

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(
                ["git", "--no-optional-locks", *args], cwd=root, capture_output=True, text=True, timeout=10
            )
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"pamarm": version, "git_commit": commit, "git_dirty": None if status is None else bool(status)}


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as one level of dotted keys, e.g. ``{"arm.physics.timestep": 0.001}``."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            flat |= flatten(value, name)
        else:
            flat[name] = value
    return flat


def config_differences(stored: Mapping[str, Any], requested: Mapping[str, Any]) -> list[str]:
    """Dotted keys whose values differ (or exist on one side only), with both values, sorted."""
    a, b = flatten(_json_roundtrip(stored)), flatten(_json_roundtrip(requested))
    missing = object()
    return [
        f"{key}: stored {a.get(key, '<absent>')!r}, requested {b.get(key, '<absent>')!r}"
        for key in sorted(set(a) | set(b))
        if a.get(key, missing) != b.get(key, missing)
    ]


def _json_roundtrip(config: Mapping[str, Any]) -> Any:
    """``config`` as it reads back from JSON (tuples become lists), so stored and new compare alike."""
    return json.loads(json.dumps(config))
