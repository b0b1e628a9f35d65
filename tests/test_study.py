"""pamarm study: statistics over seeds, seed lists, the same runs on processes and on Ray, resume."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from pamarm import cli
from pamarm.experiments.study import parse_seeds, run_study
from pamarm.learning.store import TrialStore
from pamarm.learning.study import iqr, median, tenfold_iterations, tenfold_within, trace_band

pytestmark = pytest.mark.heavy

TIMINGS = ("time_s", "ask_s", "files", "run_dir")


# --------------------------------------------------------------------------- statistics


def test_median_and_iqr_over_seeds_leave_nan_out() -> None:
    values = np.array([[1.0, 10.0], [2.0, np.nan], [3.0, 30.0], [4.0, 40.0], [5.0, 50.0]])
    np.testing.assert_allclose(median(values), [3.0, 35.0])
    np.testing.assert_allclose(iqr(values), [[2.0, 4.0], [25.0, 42.5]])
    assert np.isnan(median(np.full((3, 1), np.nan))).all()


def test_trace_band_is_quartiles_per_dof_and_iteration() -> None:
    traces = np.stack([np.full((4, 3), float(s)) for s in range(5)])  # seed s: value s everywhere
    mid, low, high = trace_band(traces)
    assert mid.shape == low.shape == high.shape == (4, 3)
    assert (mid == 2.0).all() and (low == 1.0).all() and (high == 3.0).all()


def test_tenfold_counts_seeds_whose_drop_comes_within_the_limit() -> None:
    n = 80
    flat = np.ones(n)

    def drop_at(k: int) -> np.ndarray:
        trace = np.ones(n)
        trace[k:] = 0.1
        return trace

    seeds = np.array(
        [
            [drop_at(59), drop_at(0), flat, np.full(n, np.nan)],
            [drop_at(60), drop_at(10), flat, drop_at(5)],
            [drop_at(3), flat, flat, drop_at(1)],
        ]
    )
    np.testing.assert_array_equal(tenfold_within(seeds), [2, 1, 0, 2])
    np.testing.assert_array_equal(tenfold_within(seeds, within=61), [3, 1, 0, 2])
    assert tenfold_iterations(seeds)[0][1:] == [None, None, None]  # low from the start is no drop
    assert tenfold_iterations(seeds)[1] == [60, 10, None, 5]


# --------------------------------------------------------------------------- --seeds


@pytest.mark.parametrize(
    ("text", "seeds"),
    [("0-9", list(range(10))), ("0,3,5", [0, 3, 5]), ("0-2,7", [0, 1, 2, 7]), (" 4 ", [4]), ("5-5", [5])],
)
def test_seed_lists_and_ranges(text: str, seeds: list[int]) -> None:
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "got ''"),
        ("0,,2", "got ''"),
        ("a-3", "got 'a-3'"),
        ("-1", "got '-1'"),
        ("1-2-3", "got '1-2-3'"),
        ("5-2", "runs backwards; write 2-5"),
        ("0-2,1", "[1] listed more than once"),
        ("4294967296", "allowed range [0, 4294967295], got 4294967296"),
        ("\uff11", "expected N or N-M"),  # a full-width digit is not a seed
        ("1-\u00b2", "expected N or N-M"),  # nor a superscript
        ("0-1000000", "at most 1000 seeds per study, got 1000001"),
        ("0-600,1000-1500", "at most 1000 seeds"),
    ],
)
def test_bad_seed_lists_are_refused_by_name(text: str, fragment: str) -> None:
    with pytest.raises(ValueError, match="--seeds") as err:
        parse_seeds(text)
    assert fragment in str(err.value)


def test_the_command_line_refuses_bad_seeds_and_a_ray_address_without_ray(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert cli.main(["study", "--seeds", "3-1", "--out", str(tmp_path / "a")]) == cli.EXIT_USAGE
    assert "--seeds" in capsys.readouterr().err
    argv = ["study", "--seeds", "0", "--ray-address", "127.0.0.1:6379", "--out", str(tmp_path / "b")]
    assert cli.main(argv) == cli.EXIT_USAGE
    assert "needs --backend ray" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


@pytest.mark.usefixtures("without_ray")
def test_the_ray_backend_without_ray_is_a_usage_error_naming_the_extra(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    argv = ["study", "--seeds", "0", "--backend", "ray", "--out", str(tmp_path / "c")]
    assert cli.main(argv) == cli.EXIT_USAGE
    assert "pip install 'pamarm[ray]'" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


# --------------------------------------------------------------------------- runs


def _results(out: Path, seeds: list[int]) -> list[dict]:  # type: ignore[type-arg]
    results = []
    for s in seeds:
        result = json.loads((out / f"seed_{s}" / "result.json").read_text())
        results.append({k: v for k, v in result.items() if k not in TIMINGS})
    return results


def _trials(out: Path, seed: int) -> list:  # type: ignore[type-arg]
    with TrialStore.open(out / f"seed_{seed}", read_only=True) as store:
        return store.trials()


def test_a_study_on_ray_repeats_the_process_study_and_resumes(local_ray: str, tmp_path: Path) -> None:
    seeds = [0, 1]
    by_process = run_study(tmp_path / "process", seeds, 2, backend="process", workers=2)
    by_ray = run_study(tmp_path / "ray", seeds, 2, backend="ray", workers=2)
    assert _results(tmp_path / "process", seeds) == _results(tmp_path / "ray", seeds)
    for s in seeds:
        a, b = _trials(tmp_path / "process", s), _trials(tmp_path / "ray", s)
        assert len(a) == 8 and all(x.same_outcome(y) for x, y in zip(a, b, strict=True))
    assert not _trials(tmp_path / "ray", 0)[0].same_outcome(_trials(tmp_path / "ray", 1)[0])
    for key in (
        "rmse_manual_deg",
        "rmse_optimized_deg_median",
        "rmse_optimized_deg_iqr",
        "tenfold_within_60",
    ):
        np.testing.assert_array_equal(by_process[key], by_ray[key])
    assert by_ray["seeds_run"] == seeds and Path(by_ray["files"]["mintrace"]).is_file()
    assert "| DoF4 |" in Path(by_ray["files"]["study"]).read_text()

    # seed 1 interrupted after its 7th trial: the rerun resumes it alone, to the same end
    run_dir = tmp_path / "ray" / "seed_1"
    (run_dir / "result.json").unlink()
    with sqlite3.connect(run_dir / "trials.sqlite") as db:
        db.execute("DELETE FROM trials WHERE dof = 3 AND iteration = 1")
    again = run_study(tmp_path / "ray", seeds, 2, backend="ray", workers=2)
    assert again["seeds_run"] == [1] and again["seeds_skipped"] == [0]
    assert _results(tmp_path / "ray", seeds)[1] == {
        **_results(tmp_path / "process", seeds)[1],
        "resumed_trials": 7,
    }
    assert all(
        x.same_outcome(y)
        for x, y in zip(_trials(tmp_path / "process", 1), _trials(tmp_path / "ray", 1), strict=True)
    )


def test_a_study_refuses_a_seed_directory_of_another_run(tmp_path: Path) -> None:
    run_study(tmp_path, [3], 1)
    with pytest.raises(ValueError, match="iterations"):
        run_study(tmp_path, [3], 2)


def test_a_rerun_on_a_subset_of_the_seeds_keeps_every_finished_seed_in_the_table(tmp_path: Path) -> None:
    first = run_study(tmp_path, [3, 4], 1)
    again = run_study(tmp_path, [4], 1)
    assert again["seeds"] == [3, 4] and again["seeds_run"] == [] and again["seeds_merged"] == [3]
    assert again["rmse_optimized_deg_median"].tolist() == first["rmse_optimized_deg_median"].tolist()
    assert "over 2 seeds (3, 4)" in (tmp_path / "study.md").read_text()
