"""The arm's MuJoCo model, loaded from ``arm.xml`` beside this module."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

ARM_XML = Path(__file__).with_name("arm.xml")


def load_model(timestep: float = 0.001, joint_limit_deg: float = 85.0) -> mujoco.MjModel:
    """Compile ``arm.xml`` with the given physics timestep (s) and symmetric joint limits (deg)."""
    model = mujoco.MjModel.from_xml_path(str(ARM_XML))
    model.opt.timestep = timestep
    model.jnt_range[:] = np.radians([-joint_limit_deg, joint_limit_deg])
    return model
