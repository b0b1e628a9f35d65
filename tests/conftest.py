"""Fixtures shared by the test modules.

Test files are named ``test_<module or command>.py`` after what they test (``test_sim.py`` for
``pamarm/robot/sim.py``, ``test_track.py`` for ``pamarm track``), with ``_<aspect>`` for a second
file on the same thing (``test_sim_limits.py``, ``test_batch_ray.py``); ``test_benchmarks_<script>.py``
runs ``benchmarks/<script>.py --quick`` (one file per script, so that the scheduler spreads the
slow ones over the workers); ``toy_robot.py``, ``quick_benchmark.py`` and ``file_tree.py`` are helpers
the tests import. Every file can run beside the others (``pytest -n 3``, ``make test``'s three workers):
temporary folders, free loopback ports, a Ray instance of their worker's own.

numba's cache holds every kernel before the suite starts (``make test`` runs ``python -m
pamarm.precompile`` first, :mod:`pamarm.precompile`): a process that needs a kernel the cache lacks
compiles it itself (seconds to tens of seconds each; the suite starts many such processes at once).

Files marked ``pytestmark = pytest.mark.heavy`` (a whole benchmark, experiment or Ray study: tens of
seconds each) are scheduled first, the others after them by number of tests, so that no long file
starts last and leaves one worker idle (xdist's own order, by number of tests, puts the one-test
benchmark files at the end). The unit of scheduling is the file (``--dist loadgroup`` with one
``xdist_group`` per file), except that the files using :func:`local_ray` form one group: they run in
one worker and share its Ray instance (a local Ray takes seconds to start and to stop).

Each process of the suite, and each subprocess it starts, runs its OpenMP and BLAS pools (torch,
MKL, OpenBLAS) on one thread (``OMP_NUM_THREADS=1`` unless set): three workers share two cores, and
a pool of two threads per worker spent its waits spinning (``tests/test_mobo.py`` 29 → 12 CPU-s on
the loaded machine). numba's ``prange`` keeps its own ``NUMBA_NUM_THREADS``.
"""

import os
import sys
from collections import Counter

import pytest

RAY_GROUP = "ray"
"""The ``xdist_group`` of every file with a test that uses :func:`local_ray`."""
ON_RAY = pytest.StashKey[set[str]]()
"""The files of :data:`RAY_GROUP`."""

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before any test module imports torch or numpy


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "heavy: the file runs a whole benchmark, experiment or Ray study (scheduled first)"
    )
    if hasattr(config.option, "loadscopereorder"):  # xdist: keep the order of the collection below
        config.option.loadscopereorder = False


def _file(item: pytest.Item) -> str:
    return item.nodeid.split("::")[0]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Heavy files first, then files with more tests before files with fewer (each file's tests in
    order); each file its own ``xdist_group``, the files using Ray one group together."""
    count = Counter(_file(item) for item in items)
    heavy = {_file(item) for item in items if item.get_closest_marker("heavy")}
    on_ray = {_file(item) for item in items if "local_ray" in getattr(item, "fixturenames", ())}
    config.stash[ON_RAY] = on_ray
    items.sort(key=lambda item: (_file(item) not in heavy, _file(item) not in on_ray, -count[_file(item)]))
    for item in items:
        item.add_marker(pytest.mark.xdist_group(RAY_GROUP if _file(item) in on_ray else _file(item)))


@pytest.fixture
def local_ray() -> str:
    """A local Ray instance of 2 CPUs shared by the Ray group's tests in this process: started by the
    first that asks for it, shut down after the group's last test (:func:`pytest_runtest_teardown`);
    its address (``HOST:PORT``). Code under test finds it running (``ray.is_initialized()``) and
    uses it; a subprocess joins it by the address."""
    ray = pytest.importorskip("ray")
    if not ray.is_initialized():
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    return ray.get_runtime_context().gcs_address


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    """After the last test of the Ray group in this process, shut its Ray instance down (an idle local
    Ray still takes about a tenth of a core)."""
    if nextitem is not None and _file(nextitem) in item.config.stash.get(ON_RAY, set()):
        return
    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():
        ray.shutdown()


@pytest.fixture
def without_ray(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``import ray`` fail for the test, as on a machine without the ``ray`` extra.

    A ``None`` entry in ``sys.modules`` makes both the import statement and
    ``importlib.import_module`` raise ``ImportError``.
    """
    for name in [m for m in sys.modules if m == "ray" or m.startswith("ray.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "ray", None)
