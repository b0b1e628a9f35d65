"""The wheel carries everything the package reads at run time (built here, not installed)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_wheel_holds_the_model_the_default_configuration_and_the_entry_points(tmp_path: Path) -> None:
    src = tmp_path / "src"
    shutil.copytree(REPO / "pamarm", src / "pamarm", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    subprocess.run(
        [
            sys.executable,
            "-m",
            "build",
            "--wheel",
            "--no-isolation",
            "--outdir",
            str(tmp_path / "dist"),
            str(src),
        ],
        capture_output=True,
        check=True,
        timeout=300,
    )
    (wheel,) = (tmp_path / "dist").glob("pamarm-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        configs = [f"pamarm/configs/{p.name}" for p in (REPO / "pamarm" / "configs").glob("*.toml")]
        assert {"pamarm/configs/arm.toml", "pamarm/configs/control.toml"} <= set(configs)
        models = [f"pamarm/{p.parent.name}/{p.name}" for p in (REPO / "pamarm").glob("*/*.xml")]
        assert {"pamarm/robot/arm.xml", "pamarm/world/table_tennis.xml"} <= set(models)
        for packaged in (*models, *configs):
            assert packaged in names
            assert archive.read(packaged) == (REPO / packaged).read_bytes()
        assert "pamarm/__main__.py" in names
        (entry_points,) = (n for n in names if n.endswith(".dist-info/entry_points.txt"))
        assert "pamarm = pamarm.cli:main" in archive.read(entry_points).decode()
    assert sorted(p.name for p in (REPO / "pamarm" / "configs").glob("*.toml")) == [
        "adapt.toml",
        "arm.toml",
        "ball.toml",
        "control.toml",
        "identification.toml",
        "return_env.toml",
        "return_learning.toml",
        "returns.toml",
        "table_tennis.toml",
    ]
