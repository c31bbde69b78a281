"""The policy slot: image (and, for the oracle only, ground truth) in, grasp maps or world grasps out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from grasp_sim.errors import ConfigurationError, GraspSimError, lookup
from grasp_sim.grasping.types import GraspMaps, WorldGrasp

if TYPE_CHECKING:
    from grasp_sim.world.camera import RGBD
    from grasp_sim.world.world import World


@dataclass(frozen=True)
class Observation:
    """What a policy sees. ``world`` is set only for policies that declare ``uses_ground_truth``."""

    rgbd: RGBD
    table_z: float = 0.0
    world: World | None = None
    #: The table region objects are placed in, (x_lo, x_hi, y_lo, y_hi) metres; image policies may ignore
    #: everything outside it (the parked arm, the bin).
    workspace: tuple[float, float, float, float] | None = None
    #: The gripper's maximum opening (m), for policies that size their grasps to it.
    stroke: float | None = None


class Policy(ABC):
    """A grasp policy. Image policies return :class:`GraspMaps` (they then go through best-Q selection and
    deprojection exactly like a network); the oracle returns ranked :class:`WorldGrasp` candidates."""

    name: str = "policy"
    uses_ground_truth: bool = False
    #: Gaussian sigma (map pixels) applied to the quality map before peak picking; 0 where the policy's own
    #: post-processing already smoothed it (networks).
    selection_sigma: float = 2.0
    #: A peak whose (smoothed) quality is not above this is no grasp: the attempt is ``no_grasp`` (which ends a
    #: round) instead of a grasp at a pixel the policy itself rates as hopeless.
    min_quality: float = 0.0

    @abstractmethod
    def predict(self, obs: Observation) -> GraspMaps | list[WorldGrasp]:
        """Grasp maps of the image, or world grasps best first (may be empty: ``no_grasp``)."""

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "uses_ground_truth": self.uses_ground_truth}


PolicyFactory = Callable[..., Policy]
POLICIES: dict[str, PolicyFactory] = {}


def register_policy(name: str, factory: PolicyFactory) -> None:
    if name in POLICIES:
        raise ValueError(f"policy {name!r} is already registered")
    POLICIES[name] = factory


def make_policy(name: str, **kwargs: Any) -> Policy:
    """A policy by name: registered (``oracle``, ``heuristic``), ``network:<network name or checkpoint>``, or a
    plug-in ``package.module:factory`` (imported, then called with ``kwargs``). Unknown names list the valid."""
    if name.startswith("network:"):
        from grasp_sim.policies.network import NetworkPolicy

        return NetworkPolicy.from_name(name.split(":", 1)[1], **kwargs)
    if ":" in name:
        import importlib

        module, _, attr = name.partition(":")
        try:
            factory = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ConfigurationError(f"policy plug-in {name!r} cannot be loaded: {type(e).__name__}: {e}") from e
        if not callable(factory):
            raise ConfigurationError(f"policy plug-in {name!r} is a {type(factory).__name__}, not a callable factory")
        try:
            policy = factory(**kwargs)
        except GraspSimError:
            raise
        except Exception as e:
            raise ConfigurationError(f"policy plug-in {name!r}: the factory raised {type(e).__name__}: {e}") from e
        if not isinstance(policy, Policy):
            raise ConfigurationError(f"policy plug-in {name!r} returned {type(policy).__name__}, not a Policy")
        return policy
    return lookup("policy", POLICIES, name)(**kwargs)
