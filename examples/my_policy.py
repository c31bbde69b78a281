"""A policy plug-in of your own: ``python -m grasp_sim bench --policy my_policy:factory`` (with this folder on
``PYTHONPATH``), or ``grasp_sim.evaluate(TallestPoint())``.

An image policy returns :class:`~grasp_sim.grasping.types.GraspMaps`: quality, angle (rad, the jaw-closing
direction in [-pi/2, pi/2), counter-clockwise as displayed) and width (jaw opening in *map* pixels) maps of one
shape, float32, and the :class:`~grasp_sim.grasping.types.CropTransform` that maps their pixels to the full image.
It then goes through the benchmark's own peak selection, refinement and deprojection, like every network.
"""

import numpy as np

from grasp_sim.grasping.depth import height_map, workspace_mask
from grasp_sim.grasping.types import CropTransform, GraspMaps
from grasp_sim.policies.base import Observation, Policy


class TallestPoint(Policy):
    """Quality = height above the table inside the workspace; a fixed angle and a 40-px opening."""

    name = "tallest_point"

    def predict(self, obs: Observation) -> GraspMaps:
        r = obs.rgbd
        h = np.nan_to_num(height_map(r.depth, r.K, r.T_world_cam, obs.table_z), nan=0.0)
        if obs.workspace is not None:
            h = h * workspace_mask(r.depth, r.K, r.T_world_cam, obs.workspace, obs.table_z)
        quality = np.clip(h / 0.1, 0.0, 1.0).astype(np.float32)
        H, W = quality.shape
        angle = np.zeros_like(quality)
        width = np.full_like(quality, 40.0)
        # maps of the full image, 1:1 (a non-square image is covered by the identity transform)
        return GraspMaps(quality, angle, width, CropTransform.identity(W, H))


def factory() -> Policy:
    return TallestPoint()
