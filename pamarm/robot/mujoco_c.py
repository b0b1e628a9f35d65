"""MuJoCo's C library as the compiled physics loop calls it: ``mj_step1``, ``mj_step2`` and raw pointers.

The ``mujoco`` package offers no public way to hand its C library or an ``mjModel*`` /
``mjData*`` to compiled code, so the two places that depend on its layout live here and
fail with a message naming the platform and the MuJoCo version: the shared library is looked
up beside the package under the platform's file name, and the pointers are read from the
bindings' ``_address`` attribute.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import llvmlite.binding as llvm
import mujoco
from numba import types

LIBRARY_NAMES = {"linux": ("libmujoco.so*",), "darwin": ("libmujoco*.dylib",), "win32": ("mujoco*.dll",)}
"""File-name patterns of MuJoCo's shared library per ``sys.platform`` family."""


def _platform() -> str:
    return "linux" if sys.platform.startswith("linux") else sys.platform


def library_path() -> Path:
    """The MuJoCo shared library that the ``mujoco`` package ships and loaded."""
    folder = Path(mujoco.__file__).parent
    patterns = LIBRARY_NAMES.get(_platform(), tuple(p for ps in LIBRARY_NAMES.values() for p in ps))
    found = sorted(path for pattern in patterns for path in folder.glob(pattern))
    if not found:
        raise RuntimeError(
            f"cannot find MuJoCo's C library ({' or '.join(patterns)}) in {folder} "
            f"(platform {sys.platform}, mujoco {mujoco.__version__}); pamarm's compiled physics loop needs it"
        )
    return found[-1]


def register_steps() -> tuple[types.ExternalFunction, types.ExternalFunction]:
    """``mj_step1`` and ``mj_step2`` as external functions that numba links by name (so that the
    compiled loop can be cached on disk)."""
    lib = ctypes.CDLL(str(library_path()))
    signature = types.void(types.voidptr, types.voidptr)
    steps = []
    for name in ("mj_step1", "mj_step2"):
        llvm.add_symbol(name, ctypes.cast(getattr(lib, name), ctypes.c_void_p).value)
        steps.append(types.ExternalFunction(name, signature))
    return steps[0], steps[1]


def pointers(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[int, int]:
    """The ``mjModel*`` and ``mjData*`` behind the Python bindings, as integers."""
    try:
        return int(model._address), int(data._address)
    except AttributeError as err:
        raise RuntimeError(
            f"mujoco {mujoco.__version__} on {sys.platform} does not expose the MjModel/MjData pointers "
            "(attribute _address) that pamarm's compiled physics loop needs; use a mujoco release that does "
            "(3.x and 4.x do)"
        ) from err
