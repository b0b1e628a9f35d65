"""MuJoCo's C library as the compiled physics loop calls it: ``mj_step1``, ``mj_step2`` and raw pointers.

The ``mujoco`` package offers no public way to hand its C library or an ``mjModel*`` /
``mjData*`` to compiled code, so the two places that depend on its layout live here and
fail with a message naming the platform and the MuJoCo version: the shared library is looked
up beside the package under the platform's file name, and the pointers are read from the
bindings' ``_address`` attribute. :func:`addresses` packs the pointers and the addresses of the
arrays the loop reads and writes into one int64 array, so that a compiled call takes one argument
for all of MuJoCo instead of one array per view (:func:`f8_pointer`, :func:`i4_pointer` turn them
back into pointers inside compiled code).
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import llvmlite.binding as llvm
import mujoco
import numpy as np
from numba import types
from numba.extending import intrinsic

from pamarm.robot.interface import N_DOF

LIBRARY_NAMES = {"linux": ("libmujoco.so*",), "darwin": ("libmujoco*.dylib",), "win32": ("mujoco*.dll",)}
"""File-name patterns of MuJoCo's shared library per ``sys.platform`` family."""

QPOS, QVEL, QACC, QFRC, FRICTION, MARGIN, WARNING, MODEL, DATA = range(9)
"""Entries of :func:`addresses`: ``qpos``, ``qvel``, ``qacc``, ``qfrc_applied`` (4,) float64 of the
``mjData``, ``dof_frictionloss``, ``jnt_margin`` (4,) float64 of the ``mjModel``, the
``mjWarningStat`` array (``{int lastinfo; int number}`` per warning), ``mjModel*``, ``mjData*``."""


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


def addresses(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(9,) int64 addresses of the MuJoCo arrays the compiled loop uses (``QPOS`` ... ``DATA``).

    Raises:
        RuntimeError: a layout other than four float64 values per view or ``{int, int}`` per warning.
    """
    views = (data.qpos, data.qvel, data.qacc, data.qfrc_applied, model.dof_frictionloss, model.jnt_margin)
    for view in views:
        if not view.flags["C_CONTIGUOUS"] or view.dtype != np.float64 or view.size != N_DOF:
            raise RuntimeError(
                "MuJoCo's qpos/qvel/qacc/qfrc_applied/dof_frictionloss/jnt_margin layout changed"
            )
    warning = data.warning.lastinfo
    if data.warning.number.ctypes.data - warning.ctypes.data != 4 or warning.strides != (8,):
        raise RuntimeError("MuJoCo's mjWarningStat layout changed (expected {int lastinfo; int number})")
    return np.array(
        [v.ctypes.data for v in views] + [warning.ctypes.data, *pointers(model, data)], dtype=np.int64
    )


def pointer_at(kind: types.Type):  # type: ignore[no-untyped-def]
    """An intrinsic turning an integer address into a pointer to ``kind`` (compiled code only; a
    numba record type gives a pointer to records of a numpy structured array)."""

    @intrinsic
    def pointer(typingctx, address):  # type: ignore[no-untyped-def]
        sig = types.CPointer(kind)(types.int64)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(kind)))

        return sig, codegen

    return pointer


f8_pointer = pointer_at(types.float64)
"""The float64 pointer at an integer address."""
i4_pointer = pointer_at(types.int32)
"""The int32 pointer at an integer address."""
b1_pointer = pointer_at(types.boolean)
"""The pointer to one-byte booleans (numpy ``bool``) at an integer address."""
