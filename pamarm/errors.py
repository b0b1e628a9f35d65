"""The errors the command line reports in one line, without a traceback.

* :class:`UsageError` (exit status 2): the command line cannot be carried out as given (an
  unusable ``--out``, options that contradict each other); argparse's own errors exit with 2 too.
* Runtime errors (exit status 1): ``ValueError`` (which includes
  :class:`pamarm.config.ConfigError` and :class:`pamarm.learning.store.StoreError`), ``OSError``
  and :class:`pamarm.robot.interface.RobotFault` (the robot cannot continue).
"""

from __future__ import annotations

from pamarm.robot.interface import RobotFault


class UsageError(Exception):
    """The command line cannot be carried out as given; the message names the option and the reason."""


RUNTIME_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, RobotFault)
"""Expected failures while a command runs: reported in one line with exit status 1."""
