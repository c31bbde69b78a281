"""Analytic grasp labels from object geometry: antipodal contacts within the friction cone, checked for the pads'
extent and for a collision-free open gripper.

For each object on the table, points are sampled on its mesh (the compiled visual mesh, posed as simulated). A
point whose outward normal ``n`` tilts less than the friction half-angle from horizontal proposes the horizontal
closing direction ``h = −n_xy``. Along that line (at the point's height, or higher when the pads would touch the
table) the object is cut by rays:

* the *contacts* are the first and the last intersection of the central line with the mesh — where closing jaws
  first touch it from outside;
* *antipodal*: the face normals at both contacts lie within the friction cone about the closing line (the 3-D
  angle, so sloped faces count);
* *pad extent*: four more lines, at the pad's edges across and along the approach, must not meet the object
  further out than the contacts (by ``band_tolerance``): otherwise another part of the object meets the pads first;
* *width*: the contact distance plus the clearance fits in the stroke.

Then the open gripper is checked against the whole scene on the height map of the overhead camera (perfect depth,
so what the camera sees from above is what the fingers meet; anything under an overhang counts as solid, which is
conservative): both finger footprints (pad width × finger thickness, ``clearance / 2`` outside each contact) must be
clear down to the fingertips, and between the jaws nothing may reach the palm.

Each label is a :class:`Label`: TCP position (pad centre midway between the contacts), world yaw of the closing
direction, contact width, object index. Labels are thinned by non-maximum suppression (centre distance and angle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from grasp_sim import geometry as geo


@dataclass(frozen=True)
class LabelConfig:
    """Labelling parameters (metres, degrees)."""

    samples_per_object: int = 300  # surface points tried per object
    friction_deg: float = 26.6  # friction-cone half-angle, atan(0.5): a conservative pad friction
    band_tolerance: float = 0.002  # another part may stick out this far at the pad edges
    min_width: float = 0.004
    clearance: float = 0.01  # total opening beyond the contact width (as the deprojection adds)
    finger_thickness: float = 0.02  # along the closing direction, pad and finger behind it
    table_clearance: float = 0.004  # fingertips at least this far above the table
    collision_margin: float = 0.002
    nms_distance: float = 0.006  # labels closer than this and within nms_angle_deg are one
    nms_angle_deg: float = 15.0
    max_per_object: int = 40


@dataclass(frozen=True)
class Label:
    """One grasp label in the world frame: ``position`` the TCP (pad centre, midway), ``yaw`` the closing
    direction about +z in [−π/2, π/2), ``width`` the contact distance (m), ``object`` the pool index."""

    position: tuple[float, float, float]
    yaw: float
    width: float
    object: int


def object_mesh_world(model: mujoco.MjModel, data: mujoco.MjData, body: int) -> trimesh.Trimesh:
    """The visual mesh of an object body, posed as in ``data`` (world frame)."""
    geoms = np.flatnonzero((model.geom_bodyid == body) & (model.geom_type == mujoco.mjtGeom.mjGEOM_MESH))
    visual = [g for g in geoms if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0]
    chosen = visual or list(geoms)
    if not chosen:
        raise ValueError(f"body {model.body(body).name!r} has no mesh geom")
    parts = []
    for g in chosen:
        mid = model.geom_dataid[g]
        va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        v = model.mesh_vert[va : va + vn].astype(float)
        f = model.mesh_face[fa : fa + fn].astype(np.int64)
        R = data.geom_xmat[g].reshape(3, 3)
        parts.append(trimesh.Trimesh(v @ R.T + data.geom_xpos[g], f, process=False))
    return parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)


def ray_extents(
    mesh: trimesh.Trimesh, origins: np.ndarray, dirs: np.ndarray, chunk: int = 256
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per ray (origin + t·dir, t > 0): the first and the last intersection distance with the mesh and their face
    indices (NaN and -1 where the ray misses). Möller–Trumbore on every triangle, vectorised in chunks of rays."""
    tri = mesh.triangles  # (F, 3, 3)
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    n = len(origins)
    first = np.full(n, np.nan)
    last = np.full(n, np.nan)
    f_first = np.full(n, -1)
    f_last = np.full(n, -1)
    for s0 in range(0, n, chunk):
        o = origins[s0 : s0 + chunk, None, :]  # (R, 1, 3)
        d = dirs[s0 : s0 + chunk, None, :]
        p = np.cross(d, e2[None])  # (R, F, 3)
        det = np.einsum("rfk,fk->rf", p, e1)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = o - v0[None]
        u = np.einsum("rfk,rfk->rf", tv, p) * inv
        q = np.cross(tv, e1[None])
        v = np.einsum("rk,rfk->rf", d[:, 0], q) * inv
        t = np.einsum("rfk,fk->rf", q, e2) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        t_hit = np.where(hit, t, np.inf)
        any_hit = hit.any(axis=1)
        i_first = np.argmin(t_hit, axis=1)
        i_last = np.argmax(np.where(hit, t, -np.inf), axis=1)
        rows = np.arange(len(i_first))
        sl = slice(s0, s0 + len(i_first))
        first[sl] = np.where(any_hit, t_hit[rows, i_first], np.nan)
        last[sl] = np.where(any_hit, t[rows, i_last], np.nan)
        f_first[sl] = np.where(any_hit, i_first, -1)
        f_last[sl] = np.where(any_hit, i_last, -1)
    return first, last, f_first, f_last


def _clear(
    height: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, centre: np.ndarray, h: np.ndarray,
    along: float, across: float, limit: float, n: int = 5,
) -> bool:
    """True when the scene's height map stays below ``limit`` over a rectangle (along × across) at ``centre``."""
    a = np.linspace(-0.5, 0.5, n)
    across_dir = np.array([-h[1], h[0], 0.0])
    pts = (
        centre[None, None, :]
        + a[:, None, None] * along * h[None, None, :]
        + a[None, :, None] * across * across_dir[None, None, :]
    ).reshape(-1, 3)
    pts[:, 2] = limit
    T_cam_world = geo.invert_T(T_world_cam)
    u, v, _ = geo.project(geo.transform_points(T_cam_world, pts), K)
    H, W = height.shape
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    if np.any((ui < 0) | (ui >= W) | (vi < 0) | (vi >= H)):
        return False
    z = np.nan_to_num(height[vi, ui], nan=0.0)
    return bool(np.all(z < limit))


def label_object(
    mesh: trimesh.Trimesh,
    index: int,
    height: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    *,
    stroke: float,
    pad_width: float,
    pad_length: float,
    finger_depth: float,
    table_z: float = 0.0,
    config: LabelConfig | None = None,
    rng: np.random.Generator,
) -> list[Label]:
    """Labels for one object (see the module docstring). ``height`` is the scene's world-z map from perfect
    depth (NaN invalid); ``rng`` seeds the surface samples."""
    cfg = config or LabelConfig()
    cone = math.radians(cfg.friction_deg)
    pts, faces = trimesh.sample.sample_surface(mesh, cfg.samples_per_object, seed=rng)
    normals = mesh.face_normals[faces]
    horiz = np.linalg.norm(normals[:, :2], axis=1)
    keep = horiz >= math.cos(cone)  # normal tilted less than the cone from horizontal
    pts, normals, horiz = pts[keep], normals[keep], horiz[keep]
    if len(pts) == 0:
        return []
    h = np.zeros_like(normals)
    h[:, :2] = -normals[:, :2] / horiz[:, None]
    # The pad centre (TCP) is at the contact height, or higher when the fingertips would touch the table; the
    # contact line stays at the sampled point's height, which must then lie on the lower part of the pads.
    z_low = table_z + cfg.table_clearance + 0.5 * pad_length
    zc = np.maximum(pts[:, 2], z_low)
    on_pad = pts[:, 2] >= zc - 0.45 * pad_length
    pts, normals, h, zc = pts[on_pad], normals[on_pad], h[on_pad], zc[on_pad]
    if len(pts) == 0:
        return []
    across = np.stack([-h[:, 1], h[:, 0], np.zeros(len(h))], axis=1)
    reach = float(np.linalg.norm(mesh.extents)) + 0.05
    base = pts.copy()  # the contact line (at the point's height); the pads span zc ± pad_length / 2
    up = zc + 0.45 * pad_length - pts[:, 2]
    down = zc - 0.45 * pad_length - pts[:, 2]
    offsets = [(0.0, 0.0), (0.45 * pad_width, 0.0), (-0.45 * pad_width, 0.0), (0.0, up), (0.0, down)]
    origins, dirs = [], []
    for da, dz in offsets:
        o = base - reach * h + da * across
        o[:, 2] = o[:, 2] + np.maximum(dz, table_z + 0.001 - base[:, 2])
        origins.append(o)
        dirs.append(h)
    origins = np.concatenate(origins)
    dirs = np.concatenate(dirs)
    n = len(pts)
    first, last, f_first, f_last = ray_extents(mesh, origins, dirs)
    first, last = first.reshape(len(offsets), n), last.reshape(len(offsets), n)
    f_first, f_last = f_first[:n], f_last[:n]
    c1, c2 = first[0], last[0]
    ok = np.isfinite(c1) & np.isfinite(c2)
    width = c2 - c1
    ok &= (width >= cfg.min_width) & (width + cfg.clearance <= stroke)
    band_first = np.nanmin(first[1:], axis=0, initial=np.inf)
    band_last = np.nanmax(last[1:], axis=0, initial=-np.inf)
    with np.errstate(invalid="ignore"):
        ok &= ~(band_first < c1 - cfg.band_tolerance) & ~(band_last > c2 + cfg.band_tolerance)
    fn = mesh.face_normals
    cos_cone = math.cos(cone)
    n1 = fn[np.where(f_first >= 0, f_first, 0)]
    n2 = fn[np.where(f_last >= 0, f_last, 0)]
    ok &= np.einsum("ij,ij->i", n1, -h) >= cos_cone
    ok &= np.einsum("ij,ij->i", n2, h) >= cos_cone

    labels: list[Label] = []
    for k in np.flatnonzero(ok):
        centre = base[k] - reach * h[k] + 0.5 * (c1[k] + c2[k]) * h[k]
        centre[2] = zc[k]
        tip = centre[2] - 0.5 * pad_length - cfg.collision_margin
        off = 0.5 * width[k] + 0.5 * cfg.clearance + 0.5 * cfg.finger_thickness
        if not all(
            _clear(height, K, T_world_cam, centre + s * off * h[k], h[k], cfg.finger_thickness, pad_width, tip)
            for s in (-1.0, 1.0)
        ):
            continue
        palm = centre[2] - 0.5 * pad_length + finger_depth - cfg.collision_margin
        if not _clear(height, K, T_world_cam, centre, h[k], width[k] + cfg.clearance, pad_width, palm):
            continue
        yaw = float(geo.wrap_half_pi(math.atan2(h[k][1], h[k][0])))
        labels.append(Label((float(centre[0]), float(centre[1]), float(centre[2])), yaw, float(width[k]), index))
    return _nms(labels, cfg, rng)


def _nms(labels: list[Label], cfg: LabelConfig, rng: np.random.Generator) -> list[Label]:
    """Keep labels at least ``nms_distance`` or ``nms_angle_deg`` apart, in a seeded random order (no label
    is better than another: they are all antipodal and clear), at most ``max_per_object``."""
    order = rng.permutation(len(labels))
    kept: list[Label] = []
    max_ang = math.radians(cfg.nms_angle_deg)
    for i in order:
        a = labels[i]
        pa = np.array(a.position)
        if any(
            np.linalg.norm(pa - np.array(b.position)) < cfg.nms_distance
            and abs(float(geo.grasp_angle_error(a.yaw, b.yaw))) < max_ang
            for b in kept
        ):
            continue
        kept.append(a)
        if len(kept) >= cfg.max_per_object:
            break
    return kept


__all__ = ["Label", "LabelConfig", "label_object", "object_mesh_world"]
