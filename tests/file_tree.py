"""The files under a folder with their contents, to assert that a refusal wrote nothing (shared by tests)."""

from pathlib import Path


def tree(root: Path) -> dict[str, bytes]:
    """Every file under ``root``: its path relative to ``root`` -> its bytes."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
