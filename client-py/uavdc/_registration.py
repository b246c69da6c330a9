"""Gymnasium registration of the uavdc environments."""

from __future__ import annotations

ENV_ID = "uavdc/Uavdc-v0"


def register_envs() -> None:
    """Registers ``uavdc/Uavdc-v0`` (single env and vector entry point); idempotent.

    Called at ``import uavdc``; also the ``gymnasium.envs`` entry point of the package.
    """
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="uavdc.env:UavdcEnv",
        vector_entry_point="uavdc.vector:UavdcVectorEnv",
        # The server truncates at N_max (scenario max_steps); no TimeLimit wrapper on top.
        max_episode_steps=None,
    )
