"""What some experiments read beyond the :class:`~pamarm.robot.interface.Robot` protocol.

Most experiments drive any robot through ``reset``/``step``/``vent`` and read its observations at
the control rate. The pressure step (``fig:step``) and the ballistic peaks (``fig:highvelacc``)
read the true state at the physics rate where the robot records it (a
:class:`~pamarm.robot.sim.SimulatedArm`), and its observations at the control rate otherwise (a
served or real arm): the real robot read its sensors far faster than 100 Hz, so peaks measured at
the control rate read a few percent low.
"""

from __future__ import annotations

from pamarm.robot.interface import Robot
from pamarm.robot.sim import SimulatedArm


def physics_logging(robot: Robot) -> SimulatedArm | None:
    """``robot`` with its physics-rate log switched on, or None if it keeps no such log."""
    if not isinstance(robot, SimulatedArm):
        return None
    robot.log_physics = True
    return robot
