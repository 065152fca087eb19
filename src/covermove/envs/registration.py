"""Registration of ``covermove/Route-v0`` with Gymnasium (single env and native vector env)."""

from __future__ import annotations

ENV_ID = "covermove/Route-v0"


def register() -> None:
    """Register the environment once; called by ``import covermove``."""
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="covermove.envs.route:RouteEnv",
        vector_entry_point="covermove.envs.route:RouteVectorEnv",
        disable_env_checker=False,
    )
