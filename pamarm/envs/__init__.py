"""Gymnasium environments of the hitting motion (``fig:botrack``) on the simulated arm.

Importing this package registers ``pamarm/HitTracking-v0`` (the action is the 8 desired
pressures) and ``pamarm/HitTrackingResidual-v0`` (the action corrects the pressures of the PID +
feedforward controller under ``θ_man``), and the table-tennis return of a ball,
``pamarm/TableTennisReturn-v0`` and ``pamarm/TableTennisReturnResidual-v0``
(:mod:`pamarm.envs.table_tennis`)::

    import gymnasium as gym
    import pamarm.envs  # noqa: F401

    env = gym.make("pamarm/HitTracking-v0")

or, without the import, ``gym.make("pamarm.envs:pamarm/HitTracking-v0")``. N arms in one process,
stepped in compiled code (:mod:`pamarm.envs.vector`)::

    envs = gym.make_vec("pamarm/HitTracking-v0", num_envs=64, vectorization_mode="vector_entry_point")
 Needs the ``gym``
extra (``pip install 'pamarm[gym]'``).
"""

from __future__ import annotations

from pamarm.errors import require

gymnasium = require("gymnasium", "gym")

ENV_IDS = ("pamarm/HitTracking-v0", "pamarm/HitTrackingResidual-v0")
"""The registered environment ids of the hitting motion."""
RETURN_ENV_IDS = ("pamarm/TableTennisReturn-v0", "pamarm/TableTennisReturnResidual-v0")
"""The registered environment ids of the table-tennis return."""
_ENTRY_POINTS = (
    "pamarm.envs.hit_tracking:HitTrackingEnv",
    "pamarm.envs.hit_tracking:HitTrackingResidualEnv",
    "pamarm.envs.table_tennis:TableTennisReturnEnv",
    "pamarm.envs.table_tennis:TableTennisReturnResidualEnv",
)
_VECTOR_ENTRY_POINTS = (
    "pamarm.envs.vector:HitTrackingVectorEnv",
    "pamarm.envs.vector:HitTrackingResidualVectorEnv",
    "pamarm.envs.table_tennis:TableTennisReturnVectorEnv",
    "pamarm.envs.table_tennis:TableTennisReturnResidualVectorEnv",
)


def register_envs() -> None:
    """Register :data:`ENV_IDS` and :data:`RETURN_ENV_IDS` with Gymnasium's registry (again is a no-op)."""
    for env_id, entry_point, vector in zip(
        ENV_IDS + RETURN_ENV_IDS, _ENTRY_POINTS, _VECTOR_ENTRY_POINTS, strict=True
    ):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, vector_entry_point=vector)


register_envs()
