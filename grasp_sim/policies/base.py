"""The policy slot: image (and, for the oracle only, ground truth) in, grasp maps or world grasps out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from grasp_sim.geometry import Workspace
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
    #: The table region objects are placed in (a :class:`~grasp_sim.geometry.Workspace`: ``x``, ``y`` ranges in
    #: metres; a ``(x_lo, x_hi, y_lo, y_hi)`` tuple is converted); image policies may ignore everything outside it
    #: (the parked arm, the bin).
    workspace: Workspace | None = None
    #: The gripper's maximum opening (m), for policies that size their grasps to it.
    stroke: float | None = None

    def __post_init__(self) -> None:
        if self.workspace is not None and not isinstance(self.workspace, Workspace):
            object.__setattr__(self, "workspace", Workspace.from_bounds(self.workspace))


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
    #: The image channels ``predict`` reads: ``"rgb"`` and/or ``"depth"``. The benchmark renders colour only for
    #: policies that list ``"rgb"`` (depth and segmentation are always rendered: selection and deprojection use
    #: them); without it ``obs.rgbd.rgb`` is None. The default reads both.
    modalities: tuple[str, ...] = ("rgb", "depth")

    @abstractmethod
    def predict(self, obs: Observation) -> GraspMaps | list[WorldGrasp]:
        """Grasp maps of the image, or world grasps best first (may be empty: ``no_grasp``)."""

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "uses_ground_truth": self.uses_ground_truth}
