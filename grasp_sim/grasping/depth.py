"""Depth images on the table plane: height above the table per pixel, and the pixels that look at the workspace.

Pure image geometry (depth, intrinsics ``K``, camera pose ``T_world_cam``; the table is the plane z = ``table_z``),
shared by the policies, the dataset generator and the tests.
"""

from __future__ import annotations

import numpy as np

from grasp_sim import geometry as geo


def height_map(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, table_z: float = 0.0) -> np.ndarray:
    """Height (m) above the table per pixel; NaN where the depth is invalid."""
    pts = geo.transform_points(T_world_cam, geo.depth_to_points(depth, K).reshape(-1, 3)).reshape(
        *depth.shape, 3
    )
    h = pts[..., 2] - table_z
    h[depth <= 0] = np.nan
    return h


def workspace_mask(
    depth: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    ws: geo.Workspace | tuple[float, float, float, float],
    table_z: float = 0.0,
    margin: float = 0.03,
) -> np.ndarray:
    """Pixels whose ray meets the table plane inside the workspace ``ws`` (a :class:`~grasp_sim.geometry.Workspace`
    or ``(x_lo, x_hi, y_lo, y_hi)``, m) plus ``margin``, as a boolean image."""
    H, W = depth.shape
    vv, uu = np.mgrid[0:H, 0:W]
    dirs = geo.deproject(uu, vv, np.ones_like(uu, float), K) @ np.asarray(T_world_cam)[:3, :3].T
    o = np.asarray(T_world_cam)[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (table_z - o[2]) / dirs[..., 2]
    x, y = o[0] + t * dirs[..., 0], o[1] + t * dirs[..., 1]
    x0, x1, y0, y1 = geo.Workspace.from_bounds(ws).bounds
    return (t > 0) & (x >= x0 - margin) & (x <= x1 + margin) & (y >= y0 - margin) & (y <= y1 + margin)
