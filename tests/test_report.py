"""`pamarm reproduce` end to end with a tiny tuning budget: every section lands in report.md."""

from pathlib import Path

from pamarm.cli import main


def test_reproduce_writes_a_report_with_every_experiment(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["reproduce", "--out", str(tmp_path), "--iterations", "2", "--json"]) == 0
    report = (tmp_path / "report.md").read_text()
    for section in ("Pressure step", "Ballistic", "Static", "Slow tracking", "Co-contraction", "Algorithm 1"):
        assert section in report
    for line in report.splitlines():
        if line.startswith("!["):
            assert (tmp_path / line.split("(")[1].rstrip(")")).is_file(), line
    assert '"report"' in capsys.readouterr().out
