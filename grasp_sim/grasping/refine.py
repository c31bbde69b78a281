"""Optional grasp refinement on the depth image, reported separately from the raw policy (``--refine``).

For each of the top-k peaks (best first), at its angle and at ±30° and 90° from it:

1. the height profile along the closing line through the peak, out to the stroke plus the fingers;
2. the object there: the run of pixels standing at least ``min_height`` (:data:`MIN_OBJECT_HEIGHT`) above the
   table (and within ``top_band`` of the highest point near the peak) that contains the peak, or the nearest such
   run; failing that, the whole outline within half a stroke (both walls of a ring or a cup). A run is nearly
   contiguous: gaps of up to :data:`MAX_GAP_PX` pixels (noise dips, dropped edge pixels) do not split it;
3. re-centred on that run; width = its length; dropped if it is narrower than ``min_width``
   (:data:`MIN_OBJECT_WIDTH`) or if it plus the clearance is wider than the stroke;
4. dropped unless there is an object under the pads: the height profiles parallel to the closing line, one per
   pixel across the pad's width (``pad_width``), each hold at least 2 pixels ``min_height`` or more above the
   table between the jaws, on a nearly contiguous band of lines (gaps up to :data:`MAX_GAP_PX`) spanning the pad's
   width (at most 2 lines short). Specks of depth noise on bare table are 1-3 pixels: they never fill a pad;
5. dropped if either finger would land on something: more than 5% of a finger's footprint (``finger_thickness``
   beyond the opening, ``pad_width`` across) 2 mm or more above where the fingertips will be.

The first candidate that survives is returned; ``None`` when none does.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from grasp_sim import geometry as geo
from grasp_sim.grasping.selection import GripperGeometry
from grasp_sim.grasping.types import ImageGrasp

#: Height (m) above the table that counts as an object. The lowest object top in the catalogue is the wrench's,
#: 7 mm (then the pliers' 11 mm); the depth noise on the table is 1.8 mm std per pixel for the RealSense D435 model
#: at its 0.7 m camera height and 2.3 mm for the Kinect v1 model at 1.1 m (:mod:`grasp_sim.world.noise`), so
#: 5 mm is 2.2-2.8 std above the table. Single noisy pixels still pass it (0.3-0.5% of the table): the pad-width
#: support test of step 4, not this threshold, is what rejects them.
MIN_OBJECT_HEIGHT = 0.005

#: Narrowest measured width (m) of a real object between the jaws. The thinnest grasped part in the catalogue is
#: the mug's 5 mm wall (a jaw inside the mug); edge dropout can take a pixel (~1.1 mm at 0.7 m) off each side of
#: it, so it can measure 3 mm. Half the wall keeps it and rejects runs of 1-2 pixels (1-2.5 mm at 0.7 m), the
#: width of depth-noise specks and of mixed pixels on an object's outline, which no pad can hold.
MIN_OBJECT_WIDTH = 0.0025

#: Gaps (px) that do not split a run of elevated pixels: RealSense noise takes 13% of the wrench's pixels (7 mm
#: tall) below :data:`MIN_OBJECT_HEIGHT`, and edge dropout blanks pixels at steps on an object's top; two such
#: pixels in a row are 2% likely, three 0.2%. Two objects closer than this (~2 mm) are one for the jaws anyway.
MAX_GAP_PX = 2


def _heights_along(h: np.ndarray, u: float, v: float, d: np.ndarray, t: np.ndarray, offset: float = 0.0) -> np.ndarray:
    """Heights (NaN outside the image or invalid) at u + t*d + offset*n, v + ..., n the perpendicular."""
    H, W = h.shape
    n = np.array([-d[1], d[0]])
    uu = np.rint(u + t * d[0] + offset * n[0]).astype(int)
    vv = np.rint(v + t * d[1] + offset * n[1]).astype(int)
    out = np.full(t.shape, np.nan)
    ok = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
    out[ok] = h[vv[ok], uu[ok]]
    return out


def refine_grasp(
    candidates: list[ImageGrasp],
    height: np.ndarray,
    px_per_m: float,
    gripper: GripperGeometry,
    min_height: float = MIN_OBJECT_HEIGHT,
    top_band: float = 0.03,
    finger_thickness: float = 0.02,
    open_clearance: float = 0.02,
    min_width: float = MIN_OBJECT_WIDTH,
) -> ImageGrasp | None:
    """The first of ``candidates`` that survives re-centring, re-sizing, the object-under-the-pads check and the
    finger-landing check (see the module docstring).

    height: (H, W) height above the table per pixel (m, NaN invalid); px_per_m: image pixels per metre on the
    objects (fx / depth).
    """
    clear_px = gripper.clearance * px_per_m
    open_px = open_clearance * px_per_m  # the executor opens to the width plus this
    stroke_px = gripper.stroke * px_per_m
    finger_px = finger_thickness * px_per_m
    half_pad_px = 0.5 * gripper.pad_width * px_per_m
    min_width_px = min_width * px_per_m
    if not candidates:
        return None
    best_q = max(g.quality for g in candidates)
    variants = [
        replace(g, theta=float(geo.wrap_half_pi(g.theta + dt)))
        for g in candidates
        if g.quality >= 0.25 * best_q  # the tails of a peak are not candidates of their own
        for dt in (0.0, math.pi / 6, -math.pi / 6, math.pi / 2)
    ]
    for g in variants:
        d = np.array([math.cos(g.theta), -math.sin(g.theta)])  # closing direction in (u, v)
        reach = 0.5 * stroke_px + finger_px + 2
        t = np.arange(-math.ceil(reach), math.ceil(reach) + 1, dtype=float)
        prof = _heights_along(height, g.u, g.v, d, t)
        near = np.abs(t) <= max(3.0, 0.25 * g.width_px)
        if not np.any(np.nan_to_num(prof[near], nan=0.0) > min_height):
            near = np.abs(t) <= 0.5 * stroke_px  # the peak is in a hole (a ring seen from above)
            if not np.any(np.nan_to_num(prof[near], nan=0.0) > min_height):
                continue
        top = float(np.nanmax(prof[near]))
        on = close_gaps(np.nan_to_num(prof, nan=0.0) > max(min_height, top - top_band), MAX_GAP_PX)
        for lo, hi in _runs(on, t, near, 0.5 * stroke_px):
            width_px = float(t[hi] - t[lo] + 1)
            if width_px < min_width_px or width_px + clear_px > stroke_px:
                continue
            mid = 0.5 * (t[lo] + t[hi])
            u, v = g.u + mid * d[0], g.v + mid * d[1]
            if not object_under_pads(height, u, v, d, width_px, half_pad_px, min_height):
                continue
            # Fingertips: the pad centre grasp_depth below the top, the pad half-length lower still.
            tip = max(top - gripper.grasp_depth - 0.5 * gripper.pad_length, gripper.table_clearance)
            if self_blocked(height, u, v, d, width_px, open_px, stroke_px, finger_px, half_pad_px, tip):
                continue
            return replace(g, u=float(u), v=float(v), width_px=width_px)
    return None


def close_gaps(on: np.ndarray, max_gap: int) -> np.ndarray:
    """The 1-D mask ``on`` with every run of at most ``max_gap`` False values between two True values set True."""
    out = on.copy()
    idx = np.flatnonzero(on)
    step = np.diff(idx)
    short = (step > 1) & (step <= max_gap + 1)
    for a, b in zip(idx[:-1][short], idx[1:][short], strict=True):
        out[a + 1 : b] = True
    return out


def object_under_pads(
    height: np.ndarray,
    u: float,
    v: float,
    d: np.ndarray,
    width_px: float,
    half_pad_px: float,
    min_height: float,
    min_px: int = 2,
) -> bool:
    """True when something stands between the jaws over the pad's whole width.

    The lines parallel to the closing direction ``d``, one per pixel across the pad (offsets ``-k..k`` px from
    the one through (u, v), ``k = floor(half_pad_px)``), are each sampled over the ``width_px`` between the jaws;
    a line is supported when at least ``min_px`` of those pixels stand more than ``min_height`` above the table.
    The supported lines must form a band through the centre line (gaps of up to :data:`MAX_GAP_PX` lines allowed)
    at most 2 lines short of all ``2k + 1``.

    A speck of depth noise (a few pixels anywhere) or an object narrower than a pad across the closing line is not
    an object under the pads; a ring or a cup wall, a handle or a thin strip crossing the jaws is.
    """
    half = 0.5 * (width_px - 1.0)
    ts = np.linspace(-half, half, max(1, int(round(width_px))))
    k = int(math.floor(half_pad_px))
    offsets = np.arange(-k, k + 1, dtype=float)
    need = min(min_px, ts.size)
    supported = np.array(
        [
            np.count_nonzero(np.nan_to_num(_heights_along(height, u, v, d, ts, o), nan=0.0) > min_height) >= need
            for o in offsets
        ]
    )
    band = close_gaps(supported, MAX_GAP_PX)
    if not band[k]:
        return False
    lo, hi = run_around(band, k)
    return hi - lo + 1 >= offsets.size - 2


def run_around(on: np.ndarray, c: int) -> tuple[int, int]:
    """First and last index of the run of True values in the 1-D mask ``on`` that contains index ``c``."""
    lo = hi = c
    while lo > 0 and on[lo - 1]:
        lo -= 1
    while hi < len(on) - 1 and on[hi + 1]:
        hi += 1
    return lo, hi


def _runs(on: np.ndarray, t: np.ndarray, near: np.ndarray, half_stroke_px: float) -> list[tuple[int, int]]:
    """Index ranges to try: the run of elevated pixels containing (or nearest to) the peak, then — only when the
    peak itself is not elevated (a ring or a cup seen from above) — the whole outline within half a stroke."""
    out: list[tuple[int, int]] = []
    c = int(np.argmin(np.abs(t)))
    if not on[c]:
        idx = np.flatnonzero(on & near)
        c = int(idx[np.argmin(np.abs(t[idx]))]) if idx.size else -1
    if c >= 0:
        out.append(run_around(on, c))
    if not on[int(np.argmin(np.abs(t)))]:  # only around a hole: elsewhere the outline may hold two objects
        inside = np.flatnonzero(on & (np.abs(t) <= half_stroke_px))
        if inside.size and (int(inside[0]), int(inside[-1])) not in out:
            out.append((int(inside[0]), int(inside[-1])))
    return out


def self_blocked(height, u, v, d, width_px, open_px, stroke_px, finger_px, half_pad_px, tip) -> bool:
    """True when more than 5% of either finger's landing footprint stands 2 mm or more above the fingertips
    (a few noisy or mixed edge pixels do not block)."""
    for side in (-1.0, 1.0):
        s0 = 0.5 * min(width_px + open_px, stroke_px)
        ts = side * np.arange(s0, s0 + finger_px + 1.0)
        hs = np.concatenate(
            [_heights_along(height, u, v, d, ts, off) for off in np.linspace(-half_pad_px, half_pad_px, 5)]
        )
        if np.mean(np.nan_to_num(hs, nan=0.0) > tip + 0.002) > 0.05:
            return True
    return False


def pixels_per_metre(depth: np.ndarray, K: np.ndarray, u: float, v: float) -> float:
    """fx over the depth at (u, v) (median of valid depth as a fallback)."""
    H, W = depth.shape
    z = float(depth[int(np.clip(round(v), 0, H - 1)), int(np.clip(round(u), 0, W - 1))])
    if z <= 0:
        valid = depth[depth > 0]
        z = float(np.median(valid)) if valid.size else 1.0
    return float(K[0, 0]) / z


__all__ = ["pixels_per_metre", "refine_grasp"]
