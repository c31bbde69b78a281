"""Analytic grasp labels from object geometry: antipodal contacts within the friction cone, checked for the pads'
extent and for a collision-free open gripper.

For each object on the table, points are sampled on its mesh (the compiled visual mesh, posed as simulated). A
point whose outward normal ``n`` tilts less than the friction half-angle from horizontal proposes the horizontal
closing direction ``h = −n_xy``. Along that line (at the point's height, or higher when the pads would touch the
table) the object is cut by rays:

* the *contacts* are the ends of the solid stretch of the central line that holds the sampled point: the ray hits
  are walked in order, counting entries and exits, and stretches closer than a finger (``clearance / 2 +
  finger_thickness + collision_margin``) are one, since no finger fits between them. So a mug is grasped across
  its rim (one wall), across its handle, or across its body when that fits the stroke — not only from its outer
  extremes;
* *pad extent*: four more lines, at the pad's edges across and along the approach, are cut the same way; flat pads
  touch whatever sticks out furthest between the open fingers, so the contacts widen to every stretch of those
  lines within the fingers' reach (beyond ``band_tolerance``), until nothing more does (a point where they keep
  widening — parts all along the line — is rejected);
* *antipodal*: the face normals at both (widened) contacts lie within the friction cone about the closing line
  (the 3-D angle, so sloped faces count);
* *width*: the contact distance plus the clearance fits in the stroke.

Given the object's centre of mass and mass, a grasp whose weight torque about the closing axis exceeds
``max_gravity_torque`` is rejected (a heavy object held far from its centre of mass turns out of the pads).

Then the open gripper is checked against the whole scene on the height map of the overhead camera (perfect depth,
so what the camera sees from above is what the fingers meet; anything under an overhang counts as solid, which is
conservative): both finger footprints (pad width × finger thickness, ``clearance / 2`` outside each contact) must be
clear down to the fingertips, and between the jaws nothing may reach the palm, nor may any other object reach
above the fingertips there (the jaws would close on it too). The rectangles are checked every 2 mm.

An object that yields fewer than ``min_labels`` from one round of ``samples_per_object`` points is sampled again,
up to ``max_rounds`` rounds (thin, bumpy or hollow shapes, where most points fail; easy objects draw exactly what
they did before). ``label_object(..., stats=)`` counts the rejections per check (:data:`REJECTIONS`).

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
    min_labels: int = 8  # fewer than this from one round of samples: sample again ...
    max_rounds: int = 4  # ... up to this many rounds in all
    #: how far beyond the central line's contacts the pads may first touch (something sticking out at the pads'
    #: edges moves the contact there); further, the contact is at the pad's rim and the point is rejected
    max_widening: float = float("inf")
    #: N·m about the closing axis (when the centre of mass is given). Measured (verify 0.4, 24 single scenes per
    #: set): 253 verified labels under 0.4 N·m lifted but for 3 pliers grasps at 0.16-0.19; above 0.8 N·m the
    #: 1.1 kg bleach bottle held by its neck or handle end slipped 5 of 5 (0.88-1.59 N·m), one peg board lifted.
    max_gravity_torque: float = 0.8


#: The checks a sampled point can fail, in order (the keys of ``label_object(..., stats=)``): its normal too steep
#: for the pads, its height below the pads' reach, no solid stretch along its line, a width outside the stroke,
#: faces outside the friction cone, another part at the pads' edges, a finger footprint or the palm blocked.
REJECTIONS = ("steep_normal", "below_pads", "no_stretch", "width", "not_antipodal", "pad_edges", "fingers", "palm",
              "between_jaws", "torque")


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


def ray_hits(
    mesh: trimesh.Trimesh, origins: np.ndarray, dirs: np.ndarray, max_hits: int = 16, chunk: int = 256
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every intersection of each ray (origin + t·dir, t > 0) with the mesh, nearest first, at most ``max_hits``:
    distances ``t`` (n, max_hits; inf past the last hit), face indices (-1 there) and whether the ray *enters*
    the solid at each hit (the face normal against the ray). Möller–Trumbore on every triangle, in chunks."""
    tri = mesh.triangles  # (F, 3, 3)
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    fn = mesh.face_normals
    n = len(origins)
    m = max(1, min(max_hits, len(tri)))
    t_out = np.full((n, m), np.inf)
    f_out = np.full((n, m), -1)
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
        idx = np.argpartition(t_hit, m - 1, axis=1)[:, :m] if m < t_hit.shape[1] else np.argsort(t_hit, axis=1)
        part = np.take_along_axis(t_hit, idx, axis=1)
        order = np.argsort(part, axis=1, kind="stable")
        idx = np.take_along_axis(idx, order, axis=1)
        sl = slice(s0, s0 + len(idx))
        t_out[sl] = np.take_along_axis(t_hit, idx, axis=1)
        f_out[sl] = np.where(np.isfinite(t_out[sl]), idx, -1)
    face = np.where(f_out >= 0, f_out, 0)
    entering = (np.einsum("nmk,nk->nm", fn[face], dirs) < 0) & (f_out >= 0)
    return t_out, f_out, entering


def ray_extents(
    mesh: trimesh.Trimesh, origins: np.ndarray, dirs: np.ndarray, chunk: int = 256
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per ray: the first and the last intersection distance with the mesh and their face indices (NaN and -1
    where the ray misses)."""
    t, f, _ = ray_hits(mesh, origins, dirs, max_hits=len(mesh.faces), chunk=chunk)
    fin = np.isfinite(t)
    any_hit = fin.any(axis=1)
    rows = np.arange(len(t))
    i_last = np.where(any_hit, fin.sum(axis=1) - 1, 0)
    first = np.where(any_hit, t[:, 0], np.nan)
    last = np.where(any_hit, t[rows, i_last], np.nan)
    return first, last, np.where(any_hit, f[:, 0], -1), np.where(any_hit, f[rows, i_last], -1)


def solid_intervals(t: np.ndarray, faces: np.ndarray, entering: np.ndarray) -> list[tuple[float, float, int, int]]:
    """The stretches of one ray inside the solid, as (t_in, t_out, face_in, face_out), from its hits (nearest
    first; inf past the last). The depth is counted through entries and exits, so parts that overlap (a handle
    buried in a wall) make one stretch; an exit with no open entry (a mesh not quite closed) is skipped."""
    out: list[tuple[float, float, int, int]] = []
    depth, start, f_start = 0, 0.0, -1
    for tk, fk, ek in zip(t, faces, entering, strict=True):
        if not math.isfinite(tk):
            break
        if ek:
            if depth == 0:
                start, f_start = float(tk), int(fk)
            depth += 1
        elif depth > 0:
            depth -= 1
            if depth == 0:
                out.append((start, float(tk), f_start, int(fk)))
    return out


def merge_gaps(intervals: list[tuple[float, float, int, int]], min_gap: float) -> list[tuple[float, float, int, int]]:
    """Join stretches whose gap is narrower than ``min_gap`` (no finger fits between them: the jaws close on
    both as one)."""
    merged: list[tuple[float, float, int, int]] = []
    for iv in intervals:
        if merged and iv[0] - merged[-1][1] < min_gap:
            a, _, fa, _ = merged[-1]
            merged[-1] = (a, iv[1], fa, iv[3])
        else:
            merged.append(iv)
    return merged


#: spacing of the points at which a rectangle is checked against the height map (finer than the thinnest part a
#: finger can hit: a 7 mm wrench, a 10 mm pliers handle)
CLEAR_STEP = 0.002


def _clear(
    height: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, centre: np.ndarray, h: np.ndarray,
    along: float, across: float, limit: float,
) -> bool:
    """True when the scene's height map stays below ``limit`` over a rectangle (along × across) at ``centre``,
    sampled every :data:`CLEAR_STEP` or finer, edges included."""
    a = np.linspace(-0.5, 0.5, max(2, math.ceil(along / CLEAR_STEP) + 1))
    b = np.linspace(-0.5, 0.5, max(2, math.ceil(across / CLEAR_STEP) + 1))
    across_dir = np.array([-h[1], h[0], 0.0])
    pts = (
        centre[None, None, :]
        + a[:, None, None] * along * h[None, None, :]
        + b[None, :, None] * across * across_dir[None, None, :]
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
    stats: dict[str, int] | None = None,
    centre_of_mass: np.ndarray | None = None,
    mass: float = 0.0,
    others_height: np.ndarray | None = None,
) -> list[Label]:
    """Labels for one object (see the module docstring). ``height`` is the scene's world-z map from perfect
    depth (NaN invalid); ``rng`` seeds the surface samples. An object that yields fewer than
    ``config.min_labels`` in ``samples_per_object`` points is sampled again, up to ``max_rounds`` times (bumpy,
    thin or hollow shapes, where most points fail). ``stats``, when given, counts the sampled points rejected at
    each check (:data:`REJECTIONS`), the points tried and the labels kept before thinning. ``others_height``, the
    height map of everything but this object (its own pixels NaN), rejects grasps whose closing jaws would hold
    another object too (anything of another object between the jaws above the fingertips)."""
    cfg = config or LabelConfig()
    tally = stats if stats is not None else {}
    for key in (*REJECTIONS, "candidates", "accepted"):
        tally.setdefault(key, 0)
    labels: list[Label] = []
    for _ in range(max(1, cfg.max_rounds)):
        found = _label_round(mesh, index, height, K, T_world_cam, stroke, pad_width, pad_length, finger_depth,
                             table_z, cfg, rng, centre_of_mass, mass, others_height)  # fmt: skip
        for key, v in found[1].items():
            tally[key] += v
        labels += found[0]
        if len(labels) >= cfg.min_labels:
            break
    tally["accepted"] += len(labels)
    return _nms(labels, cfg, rng)


def _label_round(
    mesh: trimesh.Trimesh, index: int, height: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, stroke: float,
    pad_width: float, pad_length: float, finger_depth: float, table_z: float, cfg: LabelConfig,
    rng: np.random.Generator, com: np.ndarray | None = None, mass: float = 0.0,
    others_height: np.ndarray | None = None,
) -> tuple[list[Label], dict[str, int]]:
    """One round of ``samples_per_object`` surface points: the labels found and the rejections per check."""
    tally = dict.fromkeys(REJECTIONS, 0)
    tally["candidates"] = cfg.samples_per_object
    cone = math.radians(cfg.friction_deg)
    pts, faces = trimesh.sample.sample_surface(mesh, cfg.samples_per_object, seed=rng)
    normals = mesh.face_normals[faces]
    horiz = np.linalg.norm(normals[:, :2], axis=1)
    keep = horiz >= math.cos(cone)  # normal tilted less than the cone from horizontal
    tally["steep_normal"] += int((~keep).sum())
    pts, normals, horiz = pts[keep], normals[keep], horiz[keep]
    if len(pts) == 0:
        return [], tally
    h = np.zeros_like(normals)
    h[:, :2] = -normals[:, :2] / horiz[:, None]
    # The pad centre (TCP) is at the contact height, or higher when the fingertips would touch the table; the
    # contact line stays at the sampled point's height, which must then lie on the lower part of the pads.
    z_low = table_z + cfg.table_clearance + 0.5 * pad_length
    zc = np.maximum(pts[:, 2], z_low)
    on_pad = pts[:, 2] >= zc - 0.45 * pad_length
    tally["below_pads"] += int((~on_pad).sum())
    pts, normals, h, zc = pts[on_pad], normals[on_pad], h[on_pad], zc[on_pad]
    if len(pts) == 0:
        return [], tally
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
    t_all, f_all, in_all = ray_hits(mesh, origins, dirs)
    fn = mesh.face_normals
    cos_cone = math.cos(cone)
    zone = 0.5 * cfg.clearance + cfg.finger_thickness  # how far outside a contact an open finger reaches
    min_gap = zone + cfg.collision_margin
    found: list[tuple[int, float, float]] = []  # (point, contact in, contact out) of the candidates that pass
    for k in range(n):
        lines = [merge_gaps(solid_intervals(t_all[r], f_all[r], in_all[r]), min_gap) for r in range(k, len(dirs), n)]
        mine = [s for s in lines[0] if s[0] - 1e-5 <= reach <= s[1] + 1e-5]  # the one the sampled point is on
        if not mine:
            tally["no_stretch"] += 1
            continue
        candidates = [mine[0]]
        if len(lines[0]) > 1:  # the whole object across its gaps too (a ring's body, when it fits the stroke)
            candidates.append((lines[0][0][0], lines[0][-1][1], lines[0][0][2], lines[0][-1][3]))
        for cand in candidates:
            why = _check_candidate(cand, lines, h[k], fn, zone, cos_cone, stroke, cfg)
            if why is None:
                found.append((k, *_widened(cand, lines, zone, cfg)[:2]))
            else:
                tally[why] += 1

    labels: list[Label] = []
    for k, ck1, ck2 in found:
        w_k = ck2 - ck1
        centre = base[k] - reach * h[k] + 0.5 * (ck1 + ck2) * h[k]
        centre[2] = zc[k]
        tip = centre[2] - 0.5 * pad_length - cfg.collision_margin
        off = 0.5 * w_k + 0.5 * cfg.clearance + 0.5 * cfg.finger_thickness
        if not all(
            _clear(height, K, T_world_cam, centre + s * off * h[k], h[k], cfg.finger_thickness, pad_width, tip)
            for s in (-1.0, 1.0)
        ):
            tally["fingers"] += 1
            continue
        palm = centre[2] - 0.5 * pad_length + finger_depth - cfg.collision_margin
        if not _clear(height, K, T_world_cam, centre, h[k], w_k + cfg.clearance, pad_width, palm):
            tally["palm"] += 1
            continue
        if others_height is not None and not _clear(
            others_height, K, T_world_cam, centre, h[k], w_k + cfg.clearance, pad_width, tip
        ):
            tally["between_jaws"] += 1
            continue
        if com is not None and gravity_torque(centre, h[k], com, mass) > cfg.max_gravity_torque:
            tally["torque"] += 1
            continue
        yaw = float(geo.wrap_half_pi(math.atan2(h[k][1], h[k][0])))
        labels.append(Label((float(centre[0]), float(centre[1]), float(centre[2])), yaw, float(w_k), index))
    return labels, tally


Stretch = tuple[float, float, int, int]


def _widened(cand: Stretch, lines: list[list[Stretch]], zone: float, cfg: LabelConfig):
    """Flat pads touch what sticks out furthest within them: the candidate's contacts widened to every stretch of
    the pad-edge lines that reaches between the open fingers (beyond ``band_tolerance``), until nothing more
    does. Returns (in, out, face in, face out, converged)."""
    a_k, b_k, fa, fb = cand
    for _ in range(4):
        grown = False
        for line in lines[1:]:
            for s_in, s_out, f_in, f_out in line:
                if s_out <= a_k - zone or s_in >= b_k + zone:
                    continue  # outside the open fingers' reach
                if s_in < a_k - cfg.band_tolerance:
                    a_k, fa, grown = s_in, f_in, True
                if s_out > b_k + cfg.band_tolerance:
                    b_k, fb, grown = s_out, f_out, True
        if not grown:
            return a_k, b_k, fa, fb, True
    return a_k, b_k, fa, fb, False


def _check_candidate(
    cand: Stretch, lines: list[list[Stretch]], h: np.ndarray, fn: np.ndarray, zone: float, cos_cone: float,
    stroke: float, cfg: LabelConfig,
) -> str | None:
    """Why a candidate closing stretch fails (a key of :data:`REJECTIONS`), or None when it passes: the widened
    contacts converge, stay within ``max_widening``, fit the stroke, and the pad normals are antipodal. A pad's
    normal is the mean of the face normals of every line that touches it (within ``band_tolerance`` of the
    contact): a flat pad on a concave bore rests on two symmetric edges, whose mean normal is the closing line."""
    a_k, b_k, _, _, converged = _widened(cand, lines, zone, cfg)
    if not converged:
        return "pad_edges"  # still growing: parts all along the line, no place for the fingers
    if cand[0] - a_k > cfg.max_widening or b_k - cand[1] > cfg.max_widening:
        return "pad_edges"  # the pads would first touch at their rim
    w_k = b_k - a_k
    if not (cfg.min_width <= w_k and w_k + cfg.clearance <= stroke):
        return "width"
    n_in, n_out = np.zeros(3), np.zeros(3)
    for line in lines:
        for s_in, s_out, f_in, f_out in line:
            if s_out <= a_k - zone or s_in >= b_k + zone:
                continue
            if abs(s_in - a_k) <= cfg.band_tolerance:
                n_in += fn[f_in]
            if abs(s_out - b_k) <= cfg.band_tolerance:
                n_out += fn[f_out]
    for v in (n_in, n_out):
        norm = np.linalg.norm(v)
        if norm < 1e-9:
            return "not_antipodal"
        v /= norm
    if n_in @ -h < cos_cone or n_out @ h < cos_cone:  # antipodal: both pads' normals within the cone
        return "not_antipodal"
    return None


def gravity_torque(tcp: np.ndarray, closing: np.ndarray, com: np.ndarray, mass: float) -> float:
    """The weight's torque (N·m) about the closing axis through the TCP: what the pads' torsional friction must
    hold when the object is lifted (the centre of mass off the axis, horizontally, across the closing line)."""
    across = np.array([-closing[1], closing[0], 0.0]) / max(1e-12, math.hypot(closing[0], closing[1]))
    return float(mass * 9.81 * abs((np.asarray(com, float) - np.asarray(tcp, float)) @ across))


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


__all__ = ["Label", "LabelConfig", "REJECTIONS", "label_object", "merge_gaps", "object_mesh_world", "ray_hits",
           "solid_intervals"]
