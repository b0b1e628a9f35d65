"""benchmarks/learners.py: every learner on the same rollouts, jobs resume from their run stores, and BO
imports a ``pamarm study`` folder.

One ``--quick`` run of every learner (a module fixture) serves all tests: the resume test works on a
copy of its output folder.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from quick_benchmark import quick

pytestmark = pytest.mark.heavy


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    """The JSON result of ``learners.py --quick`` (every learner) and its ``--out`` folder."""
    out = tmp_path_factory.mktemp("learners") / "a"
    return quick("learners.py", "--out", str(out))[0], out


def test_learners_benchmark_quick_compares_every_learner_on_the_same_rollouts(
    quick_run: tuple[dict[str, Any], Path],
) -> None:
    result, _ = quick_run
    assert result["checkpoints"] == [8] and result["seeds"] == 2
    assert set(result["learners"]) == {"bo", "cmaes", "random", "ilc"}
    for entry in result["learners"].values():
        median, iqr = entry["rmse_after_8_deg"]["median"], entry["rmse_after_8_deg"]["iqr"]
        assert len(median) == 4 and all(0.0 < m < 90.0 for m in median) and min(iqr) >= 0.0
        assert entry["rollouts"] == [8, 8] and entry["seeds"] == 2 and entry["seeds_at"] == {"8": 2}
    ilc = result["learners"]["ilc"]["rmse_after_8_deg"]["median"]
    manual = result["rmse_manual_deg"]
    assert ilc[1] < manual[1]  # eight ILC trials already beat θ_man on DoF2
    assert result["targets"]["ratio_30_to_manual"] == pytest.approx(np.array(ilc) / np.array(manual))
    assert Path(result["figure"]).is_file() and Path(result["table"]).read_text().count("| ilc |") == 4


def test_jobs_resume_from_their_stores_and_bo_imports_a_study_folder(
    quick_run: tuple[dict[str, Any], Path], tmp_path: Path
) -> None:
    first, done = quick_run
    out = tmp_path / "a"
    shutil.copytree(done, out)
    cache = out / "learners-cache"
    for path in cache.glob("ilc-b8-s*.npz"):  # the arrays go, the trial stores stay: the jobs resume
        path.unlink()
    again, _ = quick("learners.py", "--out", str(out), "--learners", "ilc")
    assert again["learners"]["ilc"]["rmse_after_8_deg"] == first["learners"]["ilc"]["rmse_after_8_deg"]
    study = tmp_path / "study"  # a pamarm study folder: one pamarm tune run per seed_<s>
    for seed in (0, 1):
        shutil.copytree(cache / f"bo-b8-s{seed}", study / f"seed_{seed}")
    imported, _ = quick(
        "learners.py",
        "--out",
        str(tmp_path / "b"),
        "--learners",
        "bo",
        "--cached-only",
        "--import-bo",
        str(study),
    )
    assert imported["learners"]["bo"]["seeds"] == 2
    assert imported["learners"]["bo"]["rmse_after_8_deg"] == first["learners"]["bo"]["rmse_after_8_deg"]
    assert len(imported["learners"]["bo"]["sources"]) == 2
