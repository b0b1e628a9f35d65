"""Fixtures shared by the test modules.

Test files are named ``test_<module or command>.py`` after what they test (``test_sim.py`` for
``pamarm/robot/sim.py``, ``test_track.py`` for ``pamarm track``), with ``_<aspect>`` for a second
file on the same thing (``test_sim_limits.py``, ``test_batch_ray.py``); ``test_benchmarks_<script>.py``
runs ``benchmarks/<script>.py --quick`` (one file per script, so that ``--dist loadfile`` spreads the
slow ones over the workers); ``toy_robot.py``, ``quick_benchmark.py`` and ``file_tree.py`` are helpers
the tests import. Every file can run beside the others (``pytest -n 2``):
temporary folders, free loopback ports, a Ray instance of its own.

Files marked ``pytestmark = pytest.mark.heavy`` (a whole benchmark, experiment or Ray study: tens of
seconds each) are scheduled first, the others after them by number of tests, so that with
``--dist loadfile`` no long file starts last and leaves one worker idle (xdist's own order, by number
of tests, puts the one-test benchmark files at the end).
"""

import sys
from collections import Counter

import pytest


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "heavy: the file runs a whole benchmark, experiment or Ray study (scheduled first)"
    )
    if hasattr(config.option, "loadscopereorder"):  # xdist: keep the order of the collection below
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Heavy files first, then files with more tests before files with fewer (each file's tests in order)."""
    count = Counter(item.nodeid.split("::")[0] for item in items)
    heavy = {item.nodeid.split("::")[0] for item in items if item.get_closest_marker("heavy")}
    items.sort(key=lambda item: (item.nodeid.split("::")[0] not in heavy, -count[item.nodeid.split("::")[0]]))


@pytest.fixture
def without_ray(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``import ray`` fail for the test, as on a machine without the ``ray`` extra.

    A ``None`` entry in ``sys.modules`` makes both the import statement and
    ``importlib.import_module`` raise ``ImportError``.
    """
    for name in [m for m in sys.modules if m == "ray" or m.startswith("ray.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "ray", None)
