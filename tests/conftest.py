"""Fixtures shared by the test modules."""

import sys

import pytest


@pytest.fixture
def without_ray(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``import ray`` fail for the test, as on a machine without the ``ray`` extra.

    A ``None`` entry in ``sys.modules`` makes both the import statement and
    ``importlib.import_module`` raise ``ImportError``.
    """
    for name in [m for m in sys.modules if m == "ray" or m.startswith("ray.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "ray", None)
