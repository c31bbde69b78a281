"""Grasp policies: the oracle, the depth heuristic, and trained networks behind one interface."""

from grasp_sim.policies import heuristic as _heuristic  # noqa: F401  (registers "heuristic")
from grasp_sim.policies import oracle as _oracle  # noqa: F401  (registers "oracle")
from grasp_sim.policies.base import Observation, Policy
from grasp_sim.policies.registry import POLICIES, make_policy, register_policy

__all__ = ["POLICIES", "Observation", "Policy", "make_policy", "register_policy"]
