"""A grasp network as a policy: the network's view (a declared crop policy), pre-processing, inference,
post-processing, and the maps handed back with the crop transform to the full image.

Crop policies (the network always sees the table at the scale it was trained at when its spec declares
``mm_per_pixel``; otherwise the crop is sized to the workspace):

* ``workspace`` — one fixed square crop centred on the workspace.
* ``objects``  — square crops centred on the ``top_n`` largest depth blobs above the table; the crop whose best
  quality is highest wins. A crop that runs off the image is padded (depth 0 = invalid, RGB 0).

The crop policy and the no-grasp threshold ``min_quality`` come from, in this order: the constructor's arguments,
the network's spec (``NetworkSpec.crop`` / ``NetworkSpec.min_quality``, stored in its manifest), the defaults here
(``workspace``, :attr:`NetworkPolicy.min_quality`); :meth:`NetworkPolicy.describe` records which.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from grasp_sim import geometry as geo
from grasp_sim.grasping.depth import capture_height_map, workspace_mask
from grasp_sim.grasping.types import CropTransform, GraspMaps
from grasp_sim.networks.base import CROP_POLICIES as NETWORK_CROP_POLICIES
from grasp_sim.policies.base import Observation, Policy

#: The crop policy names, defined in :mod:`grasp_sim.networks.base` (a spec is validated against them there).
CROP_POLICIES = NETWORK_CROP_POLICIES
#: The crop policy when neither the constructor nor the network's spec names one.
DEFAULT_CROP = "workspace"


def _crop(img: np.ndarray, u0: int, v0: int, size: int) -> np.ndarray:
    """Square crop with zero padding where it leaves the image."""
    H, W = img.shape[:2]
    out = np.zeros((size, size, *img.shape[2:]), img.dtype)
    us, vs = max(0, u0), max(0, v0)
    ue, ve = min(W, u0 + size), min(H, v0 + size)
    if ue > us and ve > vs:
        out[vs - v0 : ve - v0, us - u0 : ue - u0] = img[vs:ve, us:ue]
    return out


class NetworkPolicy(Policy):
    """Runs ``module`` (an ``nn.Module`` returning quality, cos 2θ, sin 2θ, width) under ``spec``."""

    #: postprocess() already smoothed the quality map with the spec's sigma: selection must not smooth again.
    selection_sigma = 0.0
    #: Trained quality maps are ~1 on grasps and ~0 elsewhere; a best peak at or below this means the network
    #: sees nothing graspable (an empty or out-of-view table: ~0.007 there) and the attempt is ``no_grasp``.
    #: Chosen on the development seed 7 (not the reported seed 0), refinement on: 0 / 0.02 / 0.05 / 0.1 gave
    #: single 95.0 / 93.3 / 92.5 / 90.0% and clutter 80.7 / 84.3 / 83.6 / 83.0% (higher thresholds drop the
    #: weak but real peaks on objects the dataset labels poorly: the mug, adv_c6).
    min_quality = 0.02

    def __init__(
        self,
        module: Any,
        spec: Any,
        crop: str | None = None,
        top_n: int = 3,
        trained: bool | None = True,
        min_quality: float | None = None,
    ):
        """crop, min_quality: None takes the spec's value (``spec.crop``, ``spec.min_quality``), and where the
        spec has none the default (``"workspace"``; the class attribute :attr:`min_quality`); a value given here
        wins over the spec's."""
        import torch

        if crop is not None:
            crop_source = "argument"
        elif getattr(spec, "crop", None) is not None:
            crop, crop_source = spec.crop, "spec"
        else:
            crop, crop_source = DEFAULT_CROP, "default"
        if crop not in CROP_POLICIES:
            from grasp_sim.errors import UnknownNameError

            raise UnknownNameError("crop policy", crop, CROP_POLICIES)
        self.module = module.eval()
        self.spec = spec
        self.crop_policy = crop
        self.crop_source = crop_source
        self.top_n = top_n
        self.trained = trained
        if min_quality is not None:
            if not (isinstance(min_quality, (int, float)) and 0.0 <= min_quality < 1.0):
                raise ValueError(f"min_quality must be a number in [0, 1), got {min_quality!r}")
            self.min_quality = float(min_quality)
            self.min_quality_source = "argument"
        elif getattr(spec, "min_quality", None) is not None:
            self.min_quality = float(spec.min_quality)  # validated by NetworkSpec
            self.min_quality_source = "spec"
        else:
            self.min_quality_source = "default"  # the class attribute
        self.name = f"network:{spec.name}"
        # colour only for networks that see it: a depth network's captures skip the colour pass
        self.modalities = ("depth",) if spec.modality == "depth" else ("rgb", "depth")
        self._torch = torch

    @classmethod
    def from_name(cls, name: str, checkpoint: str | None = None, crop: str | None = None, **kw: Any) -> NetworkPolicy:
        """A checkpoint path, a shipped model's name (``fagdnet_long``), a registered network (or plug-in
        ``module:factory`` / entry point), with weights from ``checkpoint`` if given (see
        :func:`~grasp_sim.networks.checkpoints.resolve_checkpoint` for the order).

        Without a checkpoint the network has its random initial weights: useful to check the plumbing, not to
        score grasps. ``crop`` and ``min_quality`` (in ``kw``) default to the spec's (see :meth:`__init__`).
        """
        from grasp_sim.networks.checkpoints import load_checkpoint, resolve_checkpoint

        path = Path(checkpoint) if checkpoint is not None else resolve_checkpoint(name)
        if path is not None:  # a checkpoint path, or the name of a shipped model (fagdnet_long)
            module, spec = load_checkpoint(path)
            return cls(module, spec, crop=crop, trained=True, **kw)
        from grasp_sim.networks import get_network

        module, spec = get_network(name)
        from grasp_sim.networks.registry import is_registered

        # a registered name has its random initial weights; a plug-in factory or an entry point may have loaded
        # its own (unknown: the run identity then names them by their parameters' sha256)
        return cls(module, spec, crop=crop, trained=False if is_registered(name) else None, **kw)

    def __getstate__(self) -> dict[str, Any]:  # the torch module reference is not picklable; it is re-imported
        state = dict(self.__dict__)
        state.pop("_torch", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        import torch

        self.__dict__.update(state)
        self._torch = torch

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "spec": self.spec.to_dict(),
            "crop": self.crop_policy,
            "crop_source": self.crop_source,
            "min_quality": self.min_quality,
            "min_quality_source": self.min_quality_source,
            "trained": self.trained,
        }

    # ----------------------------------------------------------------------------------------- view
    def crop_size_px(self, obs: Observation) -> int:
        """Full-image pixels of the square crop: the trained scale if declared, else the workspace's extent."""
        rgbd = obs.rgbd
        fx = rgbd.K[0, 0]
        cam_h = float(rgbd.T_world_cam[2, 3] - obs.table_z)
        if self.spec.mm_per_pixel:
            mm_per_px_full = 1000.0 * cam_h / fx
            return max(8, int(round(self.spec.input_size * self.spec.mm_per_pixel / mm_per_px_full)))
        if obs.workspace is None:
            return min(rgbd.depth.shape)
        x0, x1, y0, y1 = obs.workspace.bounds
        side_m = max(x1 - x0, y1 - y0) + 0.06
        return int(math.ceil(side_m * fx / cam_h))

    @staticmethod
    def _workspace_centre(obs: Observation) -> tuple[float, float]:
        rgbd = obs.rgbd
        if obs.workspace is None:
            H, W = rgbd.depth.shape
            return ((W - 1) / 2, (H - 1) / 2)
        x0, x1, y0, y1 = obs.workspace.bounds
        u, v, _ = geo.world_to_pixel([(x0 + x1) / 2, (y0 + y1) / 2, obs.table_z], rgbd.K, rgbd.T_world_cam)
        return (u, v)

    def crop_centres(self, obs: Observation) -> list[tuple[float, float]]:
        """Pixel centres of the crops the network is run on (see the module docstring)."""
        rgbd = obs.rgbd
        if self.crop_policy == "workspace" or obs.workspace is None:
            return [self._workspace_centre(obs)]
        h = np.nan_to_num(capture_height_map(rgbd, obs.table_z), nan=0.0)
        fg = (h > 0.01) & workspace_mask(rgbd.depth, rgbd.K, rgbd.T_world_cam, obs.workspace, obs.table_z)
        _, _, stats, cents = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
        order = np.argsort(-stats[1:, cv2.CC_STAT_AREA])[: self.top_n] + 1
        centres = [(float(cents[i][0]), float(cents[i][1])) for i in order if stats[i, cv2.CC_STAT_AREA] > 30]
        return centres or [self._workspace_centre(obs)]

    # ----------------------------------------------------------------------------------------- run
    def predict(self, obs: Observation) -> GraspMaps:
        from grasp_sim.networks.base import postprocess, preprocess

        rgbd = obs.rgbd
        size = self.crop_size_px(obs)
        best: tuple[float, GraspMaps] | None = None
        for cu, cv_ in self.crop_centres(obs):
            u0, v0 = int(round(cu + 0.5 - size / 2)), int(round(cv_ + 0.5 - size / 2))
            d = _crop(rgbd.depth, u0, v0, size)
            c = _crop(rgbd.rgb, u0, v0, size) if rgbd.rgb is not None else None
            x = preprocess(d, c, self.spec)
            with self._torch.inference_mode():
                out = self.module(x)
            q, ang, wid = postprocess(out, self.spec)
            maps = GraspMaps(q, ang, wid, CropTransform(u0, v0, size, self.spec.input_size))
            score = float(np.max(q))
            if best is None or score > best[0]:
                best = (score, maps)
        assert best is not None
        return best[1]
