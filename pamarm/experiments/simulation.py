"""What some experiments need beyond the :class:`~pamarm.robot.interface.Robot` protocol.

Most experiments drive any robot through ``reset``/``step``/``vent`` and read its observations at
the control rate. The pressure step (``fig:step``) and the ballistic peaks (``fig:highvelacc``)
need the true state at the physics rate, which only the simulator records.
"""

from __future__ import annotations

from pamarm.robot.interface import Robot
from pamarm.robot.sim import SimulatedArm


def physics_logging(robot: Robot, experiment: str) -> SimulatedArm:
    """``robot`` with its physics-rate log switched on.

    Raises:
        TypeError: if ``robot`` is not a :class:`SimulatedArm` (naming ``experiment`` and the type).
    """
    if not isinstance(robot, SimulatedArm):
        raise TypeError(
            f"{experiment} reads the true state at the physics rate, which only a SimulatedArm records; "
            f"got a {type(robot).__name__}"
        )
    robot.log_physics = True
    return robot
