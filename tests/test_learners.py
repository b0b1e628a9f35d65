"""benchmarks/learners.py: its jobs resume from their run stores, and BO imports a ``pamarm study`` folder."""

from __future__ import annotations

import shutil
from pathlib import Path

from quick_benchmark import quick


def test_jobs_resume_from_their_stores_and_bo_imports_a_study_folder(tmp_path: Path) -> None:
    first, _ = quick("learners.py", "--out", str(tmp_path / "a"), "--learners", "bo", "ilc")
    cache = tmp_path / "a" / "learners-cache"
    for path in cache.glob("ilc-b8-s*.npz"):  # the arrays go, the trial stores stay: the jobs resume
        path.unlink()
    again, _ = quick("learners.py", "--out", str(tmp_path / "a"), "--learners", "ilc")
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
