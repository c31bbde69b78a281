"""Gymnasium environments over the benchmark protocols (the ``[gym]`` extra: ``pip install grasp_sim[gym]``).

Importing this module registers the ids with Gymnasium (it has no plug-in discovery since 1.0, so the import is
needed; ``gymnasium.make("grasp_sim.envs:grasp_sim/Single-v0")`` imports it for you)::

    import gymnasium as gym
    import grasp_sim.envs  # noqa: F401  (registers the ids)

    env = gym.make("grasp_sim/Clutter-v0", action_type="world")

=========================  ===================  ==========================================================
id                         protocol             episode
=========================  ===================  ==========================================================
``grasp_sim/Single-v0``    ``single``           one object, one attempt
``grasp_sim/Multi-v0``     ``multi``            separated objects, until clear / 2 failures in a row / 12
``grasp_sim/Clutter-v0``   ``clutter``          a pile, until clear / 2 failures in a row / 25 attempts
=========================  ===================  ==========================================================

Every id takes the keyword arguments of :class:`~grasp_sim.envs.grasp_env.GraspEnv`; ``protocol=`` overrides the
protocol (any name, path or :class:`~grasp_sim.bench.protocols.Protocol`).
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as e:  # pragma: no cover
    raise ImportError(
        "grasp_sim.envs needs gymnasium: pip install 'grasp_sim[gym]' (or pip install 'gymnasium>=1.0')"
    ) from e

from grasp_sim.envs.grasp_env import ACTION_TYPES, GraspEnv, Timings

#: Gymnasium id → the protocol it plays.
ENV_IDS: dict[str, str] = {
    "grasp_sim/Single-v0": "single",
    "grasp_sim/Multi-v0": "multi",
    "grasp_sim/Clutter-v0": "clutter",
}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (done on import; again is a no-op)."""
    for env_id, protocol in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="grasp_sim.envs.grasp_env:GraspEnv",
            kwargs={"protocol": protocol},
            nondeterministic=False,
        )


register_envs()

__all__ = ["ACTION_TYPES", "ENV_IDS", "GraspEnv", "Timings", "register_envs"]
