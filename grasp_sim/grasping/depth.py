"""Depth images on the table plane: height above the table per pixel, and the pixels that look at the workspace.

Pure image geometry (depth, intrinsics ``K``, camera pose ``T_world_cam``; the table is the plane z = ``table_z``),
shared by the policies, the dataset generator and the tests.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from grasp_sim import geometry as geo

#: Workspace masks by (image size, K, T_world_cam, bounds, table_z, margin): they depend only on the camera and the
#: workspace, which stay the same from one capture to the next. A few entries (one per camera pose in use).
_WS_MASKS: dict[tuple[Any, ...], np.ndarray] = {}
_WS_MASKS_MAX = 8


def height_map(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, table_z: float = 0.0) -> np.ndarray:
    """Height (m) above the table per pixel; NaN where the depth is invalid."""
    pts = geo.transform_points(T_world_cam, geo.depth_to_points(depth, K).reshape(-1, 3)).reshape(
        *depth.shape, 3
    )
    h = pts[..., 2] - table_z
    h[depth <= 0] = np.nan
    return h


def capture_height_map(rgbd: Any, table_z: float = 0.0) -> np.ndarray:
    """:func:`height_map` of a capture (an :class:`~grasp_sim.world.camera.RGBD`), computed once per capture and
    table height and shared by everything that plans on it (the crop centres, the refinement, the heuristic).

    The result is read-only: copy it before changing it. The capture's arrays must not be modified after its
    first height map (nothing does: a capture is treated as immutable). Objects without a cache (anything with
    ``depth``, ``K``, ``T_world_cam`` attributes) get a fresh height map every call.
    """
    cache = getattr(rgbd, "_cache", None)
    if not isinstance(cache, dict):
        return height_map(rgbd.depth, rgbd.K, rgbd.T_world_cam, table_z)
    # The ids guard against a cache outliving the arrays it was computed from (they are fixed on a frozen RGBD).
    key = ("height_map", float(table_z), id(rgbd.depth), id(rgbd.K), id(rgbd.T_world_cam))
    h = cache.get(key)
    if h is None:
        h = height_map(rgbd.depth, rgbd.K, rgbd.T_world_cam, table_z)
        h.setflags(write=False)
        cache[key] = h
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
    or ``(x_lo, x_hi, y_lo, y_hi)``, m) plus ``margin``, as a boolean image.

    The mask depends only on the image size, ``K``, ``T_world_cam``, the workspace, ``table_z`` and ``margin`` (not
    on the depth values): it is computed once per such combination and returned read-only (copy it to change it).
    """
    H, W = depth.shape
    K_arr, T_arr = np.asarray(K, float), np.asarray(T_world_cam, float)
    bounds = tuple(float(b) for b in geo.Workspace.from_bounds(ws).bounds)
    key = ((H, W), K_arr.tobytes(), T_arr.tobytes(), bounds, float(table_z), float(margin))
    mask = _WS_MASKS.get(key)
    if mask is None:
        mask = _workspace_mask(H, W, K_arr, T_arr, bounds, table_z, margin)
        mask.setflags(write=False)
        if len(_WS_MASKS) >= _WS_MASKS_MAX:
            _WS_MASKS.pop(next(iter(_WS_MASKS)))
        _WS_MASKS[key] = mask
    return mask


def _workspace_mask(
    H: int,
    W: int,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    bounds: tuple[float, ...],
    table_z: float,
    margin: float,
) -> np.ndarray:
    vv, uu = np.mgrid[0:H, 0:W]
    dirs = geo.deproject(uu, vv, np.ones_like(uu, float), K) @ np.asarray(T_world_cam)[:3, :3].T
    o = np.asarray(T_world_cam)[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (table_z - o[2]) / dirs[..., 2]
    x, y = o[0] + t * dirs[..., 0], o[1] + t * dirs[..., 1]
    x0, x1, y0, y1 = bounds
    return (t > 0) & (x >= x0 - margin) & (x <= x1 + margin) & (y >= y0 - margin) & (y <= y1 + margin)
