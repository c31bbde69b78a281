"""A policy plug-in for the refinement tests and ``benchmarks/refine_empty_jaws.py``: quality peaks on bare table.

It is the worst case for grasp refinement: every peak it proposes is on the (textured) table, as far from every
object as the workspace allows, with a tiny jaw width. Nothing there can be grasped, so a refinement that works
returns no grasp (``no_grasp``) and one that is fooled by depth-noise specks closes the jaws on nothing
(``empty_grasp``).

1. Height above the table from the depth image (:func:`grasp_sim.grasping.depth.height_map`).
2. "Not bare table": the height, median-filtered (5x5, which takes the depth noise's specks out), above
   ``object_height``, or invalid depth in more than specks (object outlines lose depth), dilated a little;
   pixels outside the workspace are never chosen.
3. Distance (px) of every bare-table pixel to the nearest non-table pixel; ``peaks`` peaks are placed greedily,
   each at the farthest remaining pixel, then a disc of ``spacing_px`` around it is excluded for the next one.
   Only pixels at least ``clearance`` (m) from every object are used, 7 cm by default: farther than the
   refinement looks along a closing line (half the 85 mm stroke plus a 20 mm finger), so that no peak's
   refinement can find a real object. When no pixel is that far, the single farthest one is used.
4. Maps: a Gaussian quality blob per peak (1.0, 0.95, ...: all well above the refinement's 25% tail cut), the
   angle ``theta`` and ``width_px`` painted under it.

    python -m grasp_sim bench single --policy tests.table_peak_policy:factory --refine
"""

from __future__ import annotations

import cv2
import numpy as np

from grasp_sim.grasping.depth import height_map, workspace_mask
from grasp_sim.grasping.types import CropTransform, GraspMaps
from grasp_sim.policies.base import Observation, Policy


class TablePeakPolicy(Policy):
    name = "table_peak"
    selection_sigma = 0.0  # the blobs are already smooth

    def __init__(
        self,
        peaks: int = 5,
        width_px: float = 2.0,
        theta: float = 0.0,
        object_height: float = 0.003,
        spacing_px: int = 40,
        blob_sigma_px: float = 2.0,
        clearance: float = 0.07,
    ) -> None:
        self.peaks = int(peaks)
        self.width_px = float(width_px)
        self.theta = float(theta)
        self.object_height = float(object_height)
        self.spacing_px = int(spacing_px)
        self.blob_sigma_px = float(blob_sigma_px)
        self.clearance = float(clearance)

    def table_points(self, obs: Observation) -> list[tuple[int, int, float]]:
        """(u, v, distance to the nearest non-table pixel in px) of each peak, farthest from objects first."""
        r = obs.rgbd
        h = height_map(r.depth, r.K, r.T_world_cam, obs.table_z)
        smooth = cv2.medianBlur(np.nan_to_num(h, nan=0.0).astype(np.float32), 5)
        invalid = cv2.morphologyEx((~np.isfinite(h)).astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        not_table = (smooth > self.object_height) | (invalid > 0)
        not_table = cv2.dilate(not_table.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        # distanceTransform measures to the nearest zero pixel: zero = not bare table
        dist = cv2.distanceTransform((~not_table).astype(np.uint8), cv2.DIST_L2, 5)
        if obs.workspace is not None:
            dist[~workspace_mask(r.depth, r.K, r.T_world_cam, obs.workspace, obs.table_z, margin=0.0)] = 0.0
        valid = r.depth[r.depth > 0]
        clear_px = self.clearance * float(r.K[0, 0]) / (float(np.median(valid)) if valid.size else 1.0)
        H, W = dist.shape
        vv, uu = np.mgrid[0:H, 0:W]
        out = []
        for i in range(self.peaks):
            v, u = np.unravel_index(int(np.argmax(dist)), dist.shape)
            d = float(dist[v, u])
            if d <= 0.0 or (i > 0 and d < clear_px):
                break
            out.append((int(u), int(v), d))
            dist[(uu - u) ** 2 + (vv - v) ** 2 <= self.spacing_px**2] = 0.0
        return out

    def predict(self, obs: Observation) -> GraspMaps:
        H, W = obs.rgbd.depth.shape
        q = np.zeros((H, W), np.float32)
        vv, uu = np.mgrid[0:H, 0:W]
        for i, (u, v, _) in enumerate(self.table_points(obs)):
            blob = (1.0 - 0.05 * i) * np.exp(-((uu - u) ** 2 + (vv - v) ** 2) / (2.0 * self.blob_sigma_px**2))
            q = np.maximum(q, blob.astype(np.float32))
        ang = np.full((H, W), self.theta, np.float32)
        wid = np.full((H, W), self.width_px, np.float32)
        return GraspMaps(quality=q, angle=ang, width=wid, crop=CropTransform.identity(W, H))


def factory(**kwargs) -> Policy:
    return TablePeakPolicy(**kwargs)
