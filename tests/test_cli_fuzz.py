"""Property: whatever numbers the command line is given, a run ends in success or a clean error.

Exit status 0, 1 or 2; no traceback; an error is one line; nothing outside ``--out`` is written.
Values inside an option's range that would make a long run are skipped (the budgets stay tiny).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from file_tree import tree
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pamarm import cli

NUMBERS = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "1e999", "-0", "0x10", "1_0", "3.", " 2 ", "nan", "-inf", "one"]),
)
SMALL = st.one_of(st.floats(0.0, 2.0).map(repr), st.integers(-3, 9).map(str))

# (command, fixed options, option fuzzed, the longest value in its range that stays cheap)
CASES = {
    "step-response --muscle": ("step-response", [], "--muscle", 7.0),
    "step-response --target": ("step-response", [], "--target", 6.0),
    "step-response --seed": ("step-response", [], "--seed", float("inf")),
    "static --branch-s": ("static", [], "--branch-s", 1.0),
    "track --duration": ("track", ["--reference", "ramp"], "--duration", 1.0),
    "track --frequency": ("track", ["--reference", "sine", "--duration", "0.5"], "--frequency", 5.0),
}


def _too_long(text: str, cheap_up_to: float) -> bool:
    try:
        return float(text) > cheap_up_to
    except ValueError:
        return False


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=st.sampled_from(sorted(CASES)), value=st.one_of(NUMBERS, SMALL))
def test_numeric_options_end_in_success_or_a_clean_error(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, case: str, value: str
) -> None:
    command, fixed, option, cheap_up_to = CASES[case]
    assume(not _too_long(value, cheap_up_to))
    root = Path(tempfile.mkdtemp(dir=tmp_path))
    (root / "neighbor.txt").write_text("untouched\n")
    before = tree(root)
    out = root / "out"
    code = cli.main([command, *fixed, f"{option}={value}", "--out", str(out)])
    err = capsys.readouterr().err
    assert code in (0, 1, 2), (code, err)
    assert "Traceback" not in err
    if code != 0:
        assert len(err.strip().splitlines()) == 1, err
        assert err.startswith(f"pamarm {command}: error: "), err
    after = tree(root)
    outside = {k: v for k, v in after.items() if not k.startswith("out/")}
    assert outside == before
