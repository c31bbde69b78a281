"""A classical depth-only baseline that goes through the same maps → best-Q → deprojection path as a network.

1. Height above the table for every pixel, from depth, K and ``T_world_cam`` (the table plane z = 0 is known).
2. Foreground = height > ``min_height``; connected components (small ones dropped).
3. Top-surface segmentation: within a component, the pixels within ``top_band`` of its highest point (the top
   object of a pile), largest connected piece.
4. Principal axis of that top surface (PCA of its pixels); the jaws close across it (the minor axis).
5. Width from the foreground extent along the closing line through the top surface's centroid, plus a margin;
   where the centroid falls in a hole (a ring, a cup from above), across the whole outline or, failing that,
   across the wall nearest the centroid (one jaw inside). Candidates wider than the gripper's stroke are dropped.
6. Maps: a quality peak at each candidate's centroid (higher for taller, more elongated, well-fitting
   candidates), the candidate's angle and width painted over its top surface.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from grasp_sim import geometry as geo
from grasp_sim.grasping.depth import capture_height_map, workspace_mask
from grasp_sim.grasping.refine import run_around
from grasp_sim.grasping.types import CropTransform, GraspMaps
from grasp_sim.policies.base import Observation, Policy
from grasp_sim.policies.registry import register_policy


def _run(
    mask: np.ndarray, cu: float, cv: float, direction: np.ndarray, max_px: float, containing: bool
) -> tuple[float, float, float] | None:
    """Foreground along the line through (cu, cv) in ``direction``: the run containing the point
    (``containing``) or the whole extent from the first to the last foreground pixel. Returns the run's centre
    (u, v) and length in pixels, or None."""
    H, W = mask.shape
    t = np.arange(-int(max_px), int(max_px) + 1)
    lu = np.rint(cu + t * direction[0]).astype(int)
    lv = np.rint(cv + t * direction[1]).astype(int)
    ok = (lu >= 0) & (lu < W) & (lv >= 0) & (lv < H)
    on = np.zeros_like(t, dtype=bool)
    on[ok] = mask[lv[ok], lu[ok]]
    if not on.any():
        return None
    c = len(t) // 2
    if containing:
        if not on[c]:
            return None
        lo, hi = run_around(on, c)
    else:
        idx = np.flatnonzero(on)
        lo, hi = int(idx[0]), int(idx[-1])
    shift = 0.5 * (t[lo] + t[hi])  # re-centred on the run, so both jaws meet the object together
    return cu + shift * direction[0], cv + shift * direction[1], float(hi - lo + 1)


class HeuristicPolicy(Policy):
    name = "heuristic"
    modalities = ("depth",)

    def __init__(
        self,
        min_height: float = 0.005,
        top_band: float = 0.02,
        min_area_px: int = 40,
        width_margin_px: float = 4.0,
        max_width_m: float | None = None,
    ):
        self.min_height = min_height
        self.top_band = top_band
        self.min_area_px = min_area_px
        self.width_margin_px = width_margin_px
        self.max_width_m = max_width_m

    def predict(self, obs: Observation) -> GraspMaps:
        rgbd = obs.rgbd
        depth, K, T = rgbd.depth, rgbd.K, rgbd.T_world_cam
        H, W = depth.shape
        h = capture_height_map(rgbd, obs.table_z)
        fg = np.nan_to_num(h, nan=0.0) > self.min_height
        if obs.workspace is not None:
            fg &= workspace_mask(depth, K, T, obs.workspace, obs.table_z)
        fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
        q = np.zeros((H, W), np.float32)
        ang = np.zeros((H, W), np.float32)
        wid = np.zeros((H, W), np.float32)
        max_w_m = self.max_width_m or obs.stroke or 0.2
        yy, xx = np.mgrid[0:H, 0:W]
        for lab in range(1, n):
            if stats[lab, cv2.CC_STAT_AREA] < self.min_area_px:
                continue
            comp = labels == lab
            hc = np.where(comp, np.nan_to_num(h, nan=0.0), 0.0)
            top = comp & (hc >= hc.max() - self.top_band)
            m, tl, ts, _ = cv2.connectedComponentsWithStats(top.astype(np.uint8), connectivity=8)
            if m <= 1:
                continue
            best = 1 + int(np.argmax(ts[1:, cv2.CC_STAT_AREA]))
            top = tl == best
            if top.sum() < max(10, self.min_area_px // 4):
                continue
            vs, us = np.nonzero(top)
            cu, cv_ = float(us.mean()), float(vs.mean())
            # The stroke in pixels at the depth of this object's top (a tall object looks bigger).
            top_depths = depth[vs, us]
            d_top = float(np.median(top_depths[top_depths > 0] if np.any(top_depths > 0) else depth[depth > 0]))
            max_w_px = max_w_m * K[0, 0] / d_top
            cov = np.cov(np.stack([us - cu, vs - cv_]))
            evals, evecs = np.linalg.eigh(cov)
            minor = evecs[:, 0]  # (du, dv) of the smallest spread: the closing direction
            elong = float(math.sqrt(max(evals[1], 1e-9) / max(evals[0], 1e-9)))
            height_score = 0.7 + 0.3 * min(1.0, float(np.nanmax(hc)) / 0.1)
            cands = []
            if top[int(round(cv_)), int(round(cu))]:
                run = _run(comp, cu, cv_, minor, max_w_px, containing=True)
                if run is not None:
                    cands.append((run, minor, 0.5 + 0.5 * min(elong, 3.0) / 3.0))
            else:
                # A ring or a cup seen from above (the centroid falls in the hole): across the whole outline,
                # or across the wall nearest the centroid (one jaw inside, one outside).
                run = _run(comp, cu, cv_, minor, max_w_px, containing=False)
                if run is not None:
                    cands.append((run, minor, 0.6))
                k = int(np.argmin((us - cu) ** 2 + (vs - cv_) ** 2))
                radial = np.array([us[k] - cu, vs[k] - cv_])
                if np.linalg.norm(radial) > 0:
                    radial /= np.linalg.norm(radial)
                    run = _run(comp, float(us[k]), float(vs[k]), radial, max_w_px, containing=True)
                    if run is not None:
                        cands.append((run, radial, 0.45))
            for (gu, gv, width_px), direction, shape_score in cands:
                width_px += self.width_margin_px
                if width_px > max_w_px:
                    continue
                theta = float(geo.wrap_half_pi(math.atan2(-direction[1], direction[0])))
                score = shape_score * height_score
                blob = np.exp(-((xx - gu) ** 2 + (yy - gv) ** 2) / (2 * 3.0**2))
                if score * blob.max() <= q[int(round(gv)) % H, int(round(gu)) % W]:
                    continue
                q = np.maximum(q, (score * blob).astype(np.float32))
                region = blob > 0.05
                ang[region] = theta
                wid[region] = width_px
                break  # the first candidate that fits (candidates are in order of preference)
        return GraspMaps(quality=q, angle=ang, width=wid, crop=CropTransform.identity(W, H))


register_policy("heuristic", HeuristicPolicy)
