"""Fixtures shared by the test modules.

Test files are named ``test_<module or command>.py`` after what they test (``test_sim.py`` for
``pamarm/robot/sim.py``, ``test_track.py`` for ``pamarm track``), with ``_<aspect>`` for a second
file on the same thing (``test_sim_limits.py``, ``test_batch_ray.py``); ``test_benchmarks_<script>.py``
runs ``benchmarks/<script>.py --quick`` (one file per script, so that ``--dist loadfile`` spreads the
slow ones over the workers); ``toy_robot.py``, ``quick_benchmark.py`` and ``file_tree.py`` are helpers
the tests import. Every file can run beside the others (``pytest -n 2``):
temporary folders, free loopback ports, a Ray instance of its own.
"""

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
