"""The errors the command line reports in one line, without a traceback.

* :class:`UsageError` (exit status 2): the command line cannot be carried out as given (an
  unusable ``--out``, options that contradict each other); argparse's own errors exit with 2 too.
* Runtime errors (exit status 1): ``ValueError`` (which includes
  :class:`pamarm.config.ConfigError` and :class:`pamarm.learning.store.StoreError`), ``OSError``,
  :class:`pamarm.robot.interface.RobotFault` (the robot cannot continue) and
  :class:`MissingDependencyError` (an optional extra is not installed).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from pamarm.robot.interface import RobotFault


class UsageError(Exception):
    """The command line cannot be carried out as given; the message names the option and the reason."""


class MissingDependencyError(ImportError):
    """An optional dependency is not installed; the message names the ``pip install`` line of its extra."""


def require(module: str, extra: str) -> ModuleType:
    """Import ``module`` (dotted names allowed), or raise :class:`MissingDependencyError` naming ``extra``.

    Args:
        module: the module to import, e.g. ``"pyarrow.parquet"``.
        extra: the optional group of ``pyproject.toml`` that installs it, e.g. ``"server"``.
    """
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingDependencyError(
            f"{module.split('.')[0]} is not installed ({err}): pip install 'pamarm[{extra}]'"
        ) from err


RUNTIME_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, RobotFault, MissingDependencyError)
"""Expected failures while a command runs: reported in one line with exit status 1."""
